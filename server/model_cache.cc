#include "server/model_cache.h"

#include <algorithm>
#include <utility>

#include "codec/skill_codec.h"
#include "codec/stored_record.h"
#include "codec/task_codec.h"

namespace skill::server {
namespace {

template <typename Matrix>
std::size_t MatrixBytes(const Matrix& m) {
  return static_cast<std::size_t>(m.size()) * sizeof(typename Matrix::Scalar);
}
template <typename T>
std::size_t VectorBytes(const std::vector<T>& v) {
  return v.capacity() * sizeof(T);
}

std::size_t DmpBytes(const learning::DmpModel& d) {
  return MatrixBytes(d.centers) + MatrixBytes(d.widths) + MatrixBytes(d.weights) +
         MatrixBytes(d.progress_coefficients);
}

std::size_t GmmBytes(const learning::Gmm& g) {
  std::size_t bytes = VectorBytes(g.components);
  for (const learning::GaussianComponent& c : g.components) bytes += MatrixBytes(c.mean) + MatrixBytes(c.covariance);
  return bytes;
}

std::string Key(int kind, const std::string& name, std::uint32_t version, const std::string& created_at) {
  return std::to_string(kind) + "\n" + name + "\n" + std::to_string(version) + "\n" + created_at;
}

}  // namespace

std::size_t EstimateBytes(const learning::SkillModel& skill) {
  std::size_t bytes = sizeof(skill);
  for (const learning::Primitive& p : skill.primitives) {
    bytes += DmpBytes(p.dmp) + GmmBytes(p.selection.best.model) + VectorBytes(p.selection.best.log_likelihood_history) +
             VectorBytes(p.selection.ks) + VectorBytes(p.selection.bic) + VectorBytes(p.selection.log_likelihood) +
             MatrixBytes(p.gmr.t) + MatrixBytes(p.gmr.mean) + VectorBytes(p.gmr.covariance);
  }
  for (const learning::Segmentation& s : skill.segmentations) {
    bytes += sizeof(s) + MatrixBytes(s.speed) + MatrixBytes(s.timeline_s) + VectorBytes(s.local_minima) +
             VectorBytes(s.eliminated_minima) + VectorBytes(s.minima) + VectorBytes(s.intersections) +
             VectorBytes(s.chosen) + s.problem.capacity();
  }
  bytes += VectorBytes(skill.durations_s) + VectorBytes(skill.samples) + VectorBytes(skill.used);
  for (const learning::DemonstrationVerdict& v : skill.verdicts) bytes += sizeof(v) + v.name.capacity() + v.reason.capacity();
  for (const std::string& w : skill.warnings) bytes += sizeof(w) + w.capacity();
  for (const learning::StageTiming& t : skill.timings) bytes += sizeof(t) + t.stage.capacity();
  return bytes;
}

std::size_t EstimateBytes(const learning::TaskRollouts& rollouts) {
  std::size_t bytes = sizeof(rollouts);
  for (const auto& phase : rollouts.phases) {
    if (!phase) continue;
    // The model's copy, and per instant t, u, decay and four responses (PreparedRollout's members).
    bytes += sizeof(*phase) + DmpBytes(phase->model()) + static_cast<std::size_t>(phase->t().size()) * 7 * sizeof(double);
  }
  return bytes;
}

std::size_t ModelCache::Entry::bytes() const {
  std::size_t b = model_bytes;
  for (const Prepared& p : rollouts) b += p.bytes;
  return b;
}

ModelCache::ModelCache(storage::SkillLibrary& library, std::size_t budget_bytes)
    : library_(library), budget_(budget_bytes) {}

std::shared_ptr<const learning::SkillModel> ModelCache::Skill(const std::string& name, std::uint32_t version,
                                                              ServedVersion* served) {
  return Find<learning::SkillModel>(
      Kind::kSkill, library_.skills(), name, version,
      [](const v1::Skill& m) {
        auto model = codec::DecodeStored("skill '" + m.name() + "' version " + std::to_string(m.version()), [&m] {
          return std::make_shared<const learning::SkillModel>(codec::DecodeSkill(m));
        });
        return std::make_pair(model, EstimateBytes(*model));
      },
      served);
}

std::shared_ptr<const learning::GoalGeneraliser> ModelCache::Task(const std::string& name, std::uint32_t version,
                                                                  ServedVersion* served) {
  return Find<learning::GoalGeneraliser>(
      Kind::kTask, library_.tasks(), name, version,
      [](const v1::Task& m) {
        auto model = codec::DecodeStored("task '" + m.name() + "' version " + std::to_string(m.version()), [&m] {
          return std::make_shared<const learning::GoalGeneraliser>(codec::DecodeTask(m));
        });
        return std::make_pair(model, model->MemoryBytes());
      },
      served);
}

// First the (name, requested version) -> entry answer kept while the store is not written: no query at all. Else
// the key from Resolve, which does not read the record: a hit costs one small indexed query instead of reading and
// parsing the whole record (a task's is ~1 MB of PNG observations). On a miss the key is rebuilt from the record
// actually read, so a version replaced between the two queries is never kept under the other's key.
template <typename Model, typename Store, typename Decode>
std::shared_ptr<const Model> ModelCache::Find(Kind kind, const Store& store, const std::string& name,
                                              std::uint32_t version, Decode decode, ServedVersion* served) {
  const int k = static_cast<int>(kind);
  const std::uint64_t generation = store.generation();  // before any query: see GenerationCache
  std::string served_key = name;
  served_key.push_back('\n');
  served_key += std::to_string(version);
  std::uint64_t drops_before = 0;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    ServedAnswers& answers = served_[k];
    if (answers.generation == generation) {
      const auto it = answers.answers.find(served_key);
      if (it != answers.answers.end()) {
        ++hits_;
        Touch(*it->second.entry);
        if (served) *served = it->second.version;
        return std::static_pointer_cast<const Model>(it->second.entry->model);
      }
    }
    drops_before = drops_;
  }
  const storage::VersionInfo info = store.Resolve(name, version);
  ServedVersion answer{name, info.version};
  std::shared_ptr<const void> model;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    const auto it = entries_.find(Key(k, name, info.version, info.created_at));
    if (it != entries_.end()) {
      ++hits_;
      Touch(it->second);
      model = it->second.model;
      ServedAnswers& answers = served_[k];
      if (generation >= answers.generation) {
        if (generation > answers.generation) {
          answers.answers.clear();
          answers.generation = generation;
        }
        answers.answers[served_key] = {answer, &it->second};
      }
    } else {
      ++misses_;
    }
  }
  if (!model) {
    const auto record = store.Get(name, info.version);
    auto [decoded, bytes] = decode(record);
    answer = {record.name(), record.version()};
    const std::string key = Key(k, record.name(), record.version(), record.created_at());
    model = Keep(kind, key, record.name(), record.version(), std::move(decoded), bytes, drops_before);
    std::lock_guard<std::mutex> lock(mutex_);
    const auto it = entries_.find(key);
    ServedAnswers& answers = served_[k];
    if (it != entries_.end() && it->second.model == model && generation >= answers.generation) {
      if (generation > answers.generation) {
        answers.answers.clear();
        answers.generation = generation;
      }
      answers.answers[served_key] = {answer, &it->second};
    }
  }
  if (served) *served = answer;
  return std::static_pointer_cast<const Model>(model);
}

std::shared_ptr<const void> ModelCache::Keep(Kind kind, const std::string& key, const std::string& name,
                                             std::uint32_t version, std::shared_ptr<const void> model,
                                             std::size_t bytes, std::uint64_t drops_before) {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto it = entries_.find(key);
  if (it != entries_.end()) {  // another call decoded it first
    Touch(it->second);
    return it->second.model;
  }
  // Deleted or superseded meanwhile, or over the whole budget: served, not kept.
  if (drops_ != drops_before || bytes > budget_) return model;
  Entry& e = entries_.emplace(key, Entry{kind, name, version, model, bytes, {}, {}}).first->second;
  lru_.push_front(&entries_.find(key)->first);
  e.lru = lru_.begin();
  if (kind == Kind::kSkill) by_model_[model.get()] = &e;
  bytes_ += bytes;
  Evict();
  return model;
}

std::shared_ptr<const learning::TaskRollouts> ModelCache::Rollouts(
    const std::shared_ptr<const learning::SkillModel>& skill, double dt) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    const auto it = by_model_.find(skill.get());
    if (it != by_model_.end()) {
      auto& prepared = it->second->rollouts;
      for (std::size_t i = 0; i < prepared.size(); ++i) {
        if (prepared[i].dt != dt) continue;
        std::rotate(prepared.begin(), prepared.begin() + static_cast<std::ptrdiff_t>(i),
                    prepared.begin() + static_cast<std::ptrdiff_t>(i) + 1);
        ++hits_;
        Touch(*it->second);
        return prepared.front().rollouts;
      }
    }
    ++misses_;
  }
  // Prepared outside the lock (two calls missing at once both prepare; the results are equal).
  auto made = std::make_shared<const learning::TaskRollouts>(learning::PrepareTaskRollouts(*skill, dt));
  const std::size_t bytes = EstimateBytes(*made);
  std::lock_guard<std::mutex> lock(mutex_);
  const auto it = by_model_.find(skill.get());
  if (it == by_model_.end()) return made;  // the skill was evicted meanwhile (or never kept)
  Entry& e = *it->second;
  for (const Entry::Prepared& p : e.rollouts) {
    if (p.dt == dt) return p.rollouts;
  }
  if (e.bytes() + bytes > budget_) return made;
  e.rollouts.insert(e.rollouts.begin(), {dt, made, bytes});
  bytes_ += bytes;
  if (e.rollouts.size() > kRolloutsPerSkill) {
    bytes_ -= e.rollouts.back().bytes;
    e.rollouts.pop_back();
  }
  Touch(e);
  Evict();
  return made;
}

void ModelCache::Drop(Kind kind, const std::string& name, std::uint32_t up_to_version) {
  const std::string prefix = std::to_string(static_cast<int>(kind)) + "\n" + name + "\n";
  std::lock_guard<std::mutex> lock(mutex_);
  ++drops_;
  for (auto it = entries_.lower_bound(prefix); it != entries_.end() && it->first.compare(0, prefix.size(), prefix) == 0;) {
    const auto next = std::next(it);
    if (it->second.name == name && it->second.version <= up_to_version) Erase(it);
    it = next;
  }
}

void ModelCache::Erase(std::map<std::string, Entry>::iterator it) {
  Entry& e = it->second;
  bytes_ -= e.bytes();
  lru_.erase(e.lru);
  if (e.kind == Kind::kSkill) by_model_.erase(e.model.get());
  // Answers point at entries: drop this kind's (the next call of each name asks the store once).
  ServedAnswers& answers = served_[static_cast<int>(e.kind)];
  answers.answers.clear();
  entries_.erase(it);
}

void ModelCache::Touch(Entry& e) { lru_.splice(lru_.begin(), lru_, e.lru); }

void ModelCache::Evict() {
  while (bytes_ > budget_ && !lru_.empty()) {
    ++evictions_;
    Erase(entries_.find(*lru_.back()));
  }
}

ModelCache::Stats ModelCache::stats() const {
  std::lock_guard<std::mutex> lock(mutex_);
  Stats s;
  s.budget_bytes = budget_;
  s.bytes = bytes_;
  for (const auto& [key, e] : entries_) {
    if (e.kind == Kind::kSkill) {
      ++s.skills;
      s.rollouts += e.rollouts.size();
    } else {
      ++s.tasks;
    }
  }
  s.hits = hits_;
  s.misses = misses_;
  s.evictions = evictions_;
  return s;
}

}  // namespace skill::server
