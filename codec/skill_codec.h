// Conversion between the learning library's values and the skill.v1 messages, and protobuf JSON.
// The same message is the wire format, the stored blob and the exported JSON (DESIGN.md), so this is
// the one place that knows both sides.
#pragma once

#include <string>
#include <vector>

#include <google/protobuf/message.h>

#include "learning/skill_learner.h"
#include "skill/v1/skill.pb.h"

namespace skill::codec {

/// The learned skill as its message; `sources` name the demonstrations in the report (may be empty).
v1::Skill EncodeSkill(const learning::SkillModel& model, const std::string& name,
                      const std::vector<std::string>& sources);

/// The message as a skill ready to generate trajectories, checked with SkillModel::CheckInvariants.
/// Throws learning::LearningError naming the field at fault (a missing phase, a matrix of the wrong
/// shape, a non-finite value).
learning::SkillModel DecodeSkill(const v1::Skill& message);

/// The learning parameters as their message and back (DecodeLearningParameters throws learning::LearningError
/// naming the field at fault, e.g. an unknown DMP formulation).
v1::LearningParameters EncodeLearningParameters(const learning::SkillLearningParams& p);
learning::SkillLearningParams DecodeLearningParameters(const v1::LearningParameters& p);

/// Protobuf's JSON mapping, indented, with fields at their default values included (an export shows every
/// parameter).
std::string ToJson(const google::protobuf::Message& message);

/// Parses protobuf JSON into `message`; throws learning::LearningError naming `what` (e.g. the file) and the
/// parser's complaint.
void ParseJson(const std::string& json, google::protobuf::Message* message, const std::string& what);

}  // namespace skill::codec
