// Decoding a record read back from the library. Every record passed the codec's checks when it was stored (an
// import decodes it first, a learnt model is checked), so a refusal as invalid input now means the stored data is
// damaged: kind kDataLoss, not the caller's fault.
#pragma once

#include <string>
#include <utility>

#include "core/error.h"

namespace skill::codec {

/// Returns decode(); an invalid-input LearningError from it is rethrown as kind kDataLoss, prefixed with `record`
/// ("skill 'peg' version 3"). Other kinds (a limit, an internal check) keep theirs.
template <typename Decode>
auto DecodeStored(const std::string& record, Decode&& decode) -> decltype(std::forward<Decode>(decode)()) {
  try {
    return std::forward<Decode>(decode)();
  } catch (const learning::LearningError& e) {
    if (e.kind() != core::ErrorKind::kInvalidArgument) throw;
    throw learning::LearningError(core::ErrorKind::kDataLoss,
                                  "stored " + record + " does not decode: " + std::string(e.what()));
  }
}

}  // namespace skill::codec
