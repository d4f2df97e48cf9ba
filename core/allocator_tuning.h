// Process-wide malloc settings that vision work needs, for main() functions to apply (never called by the library
// itself: it changes the whole process). SIFT allocates and frees ~100 MB of image pyramid per scene; with glibc's
// default dynamic thresholds part of it goes back to the kernel after every call and is faulted in again, at ~10 us
// per 4 KiB page on a VM, which made one goal generalisation cost 100-440 ms instead of ~80 ms (bench_vision,
// SKILL_DEFAULT_MALLOC=1 measures the defaults). The same can be set from outside with
// GLIBC_TUNABLES=glibc.malloc.mmap_threshold=33554432:glibc.malloc.trim_threshold=536870912.
#pragma once

#include <malloc.h>

namespace skill::learning {

/// Keeps large buffers on the heap (mmap threshold at glibc's maximum, 32 MiB) and the heap's free memory in the
/// process between calls (trim threshold 512 MiB).
inline void TuneAllocatorForVision() {
  mallopt(M_MMAP_THRESHOLD, 32 << 20);
  mallopt(M_TRIM_THRESHOLD, 512 << 20);
}

}  // namespace skill::learning
