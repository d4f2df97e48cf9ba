// The server's one cache of decoded models: skills (SkillModel), tasks (GoalGeneraliser: decoded observation
// patches with their SIFT features) and each skill's prepared rollouts, under one byte budget with LRU eviction,
// so that a server that relearns and imports for months holds its memory flat.
#pragma once

#include <cstddef>
#include <cstdint>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>
#include <vector>

#include "learning/skill_learner.h"
#include "storage/skill_library.h"
#include "vision/goal_generalisation.h"

namespace skill::server {

/// Which stored version a cached model was served from (for the plan header): the record's name and version.
struct ServedVersion {
  std::string name;
  std::uint32_t version = 0;
};

/// The heap bytes a decoded skill holds, estimated from its matrices and vectors (what the cache charges).
std::size_t EstimateBytes(const learning::SkillModel& skill);
/// The same for one skill's rollouts prepared at one dt.
std::size_t EstimateBytes(const learning::TaskRollouts& rollouts);

/// Decoded models keyed by stored version (kind, name, version, created_at: a name deleted and learnt again never
/// hits the old model), charged by their estimated bytes against a budget; the least recently used are evicted
/// when a new one would exceed it. A model is also dropped when its name is deleted (Forget) and when a newer
/// version of its name is stored (Stored: an older version asked for again is decoded once more). A model larger
/// than the whole budget is served but not kept. A caller holding a model keeps it alive after its eviction.
///
/// Which stored version serves (name, requested version) is kept too, under the store's write generation
/// (storage's VersionedStore::generation(), the rule of generation_cache.h): a call whose store was not written
/// since costs no query. Thread-safe: one mutex, never held while a record is read or decoded (two calls missing
/// at once both decode; the first kept wins).
class ModelCache {
 public:
  ModelCache(storage::SkillLibrary& library, std::size_t budget_bytes);
  ModelCache(const ModelCache&) = delete;
  ModelCache& operator=(const ModelCache&) = delete;

  /// The skill (name, version: 0 = pinned or latest) ready to generate; the record is read and decoded only on a
  /// miss. `served` (optional) gets the name and version that served. Throws StorageError kNotFound as
  /// SkillStore::Get, and what decoding throws.
  std::shared_ptr<const learning::SkillModel> Skill(const std::string& name, std::uint32_t version,
                                                    ServedVersion* served);
  /// The task ready to generalise (its observations' features computed once per stored version); as Skill.
  std::shared_ptr<const learning::GoalGeneraliser> Task(const std::string& name, std::uint32_t version,
                                                        ServedVersion* served);
  /// GenerateTask's prepared rollouts of `skill` (as Skill returned it) at dt, kept with the skill's entry (at
  /// most kRolloutsPerSkill dts each, the most recent) and charged to the budget with it. Made and not kept when
  /// `skill` is no longer cached.
  std::shared_ptr<const learning::TaskRollouts> Rollouts(const std::shared_ptr<const learning::SkillModel>& skill,
                                                         double dt);

  /// Drops every cached version of skill (task) `name`: after DeleteSkill (DeleteTask).
  void ForgetSkill(const std::string& name) { Drop(Kind::kSkill, name, UINT32_MAX); }
  void ForgetTask(const std::string& name) { Drop(Kind::kTask, name, UINT32_MAX); }
  /// Drops the cached versions of skill (task) `name` older than `version`, just stored.
  void StoredSkill(const std::string& name, std::uint32_t version) { Drop(Kind::kSkill, name, version - 1); }
  void StoredTask(const std::string& name, std::uint32_t version) { Drop(Kind::kTask, name, version - 1); }

  static constexpr std::size_t kRolloutsPerSkill = 8;

  struct Stats {
    std::size_t budget_bytes = 0;
    std::size_t bytes = 0;          ///< charged by the models kept now
    std::size_t skills = 0, tasks = 0, rollouts = 0;
    std::uint64_t hits = 0, misses = 0, evictions = 0;  ///< evictions: by the budget (not deletes or new versions)
  };
  Stats stats() const;

 private:
  enum class Kind { kSkill, kTask };
  struct Entry {
    Kind kind;
    std::string name;
    std::uint32_t version = 0;
    std::shared_ptr<const void> model;  // SkillModel or GoalGeneraliser
    std::size_t model_bytes = 0;
    struct Prepared {
      double dt;
      std::shared_ptr<const learning::TaskRollouts> rollouts;
      std::size_t bytes;
    };
    std::vector<Prepared> rollouts;  // skills only; most recently made first
    std::list<const std::string*>::iterator lru;
    std::size_t bytes() const;
  };
  // What (name, requested version) resolved to, valid for one store generation.
  struct Served {
    ServedVersion version;
    Entry* entry;
  };
  struct ServedAnswers {
    std::uint64_t generation = 0;
    std::unordered_map<std::string, Served> answers;
  };

  template <typename Model, typename Store, typename Decode>
  std::shared_ptr<const Model> Find(Kind kind, const Store& store, const std::string& name, std::uint32_t version,
                                    Decode decode, ServedVersion* served);
  // Keeps `model` under `key` unless it was dropped meanwhile or is over the budget; returns the model kept.
  std::shared_ptr<const void> Keep(Kind kind, const std::string& key, const std::string& name, std::uint32_t version,
                                   std::shared_ptr<const void> model, std::size_t bytes, std::uint64_t drops_before);
  void Drop(Kind kind, const std::string& name, std::uint32_t up_to_version);
  // With mutex_ held.
  void Erase(std::map<std::string, Entry>::iterator it);
  void Touch(Entry& e);
  void Evict();

  storage::SkillLibrary& library_;
  const std::size_t budget_;
  mutable std::mutex mutex_;
  std::map<std::string, Entry> entries_;   // key: kind '\n' name '\n' version '\n' created_at
  std::list<const std::string*> lru_;      // keys of entries_, most recently used first
  std::unordered_map<const void*, Entry*> by_model_;  // skill entries by their model's address (Rollouts)
  ServedAnswers served_[2];                // by Kind
  std::size_t bytes_ = 0;
  std::uint64_t drops_ = 0;  // Drop calls so far: a miss that began before one does not keep what it decoded
  std::uint64_t hits_ = 0, misses_ = 0, evictions_ = 0;
};

}  // namespace skill::server
