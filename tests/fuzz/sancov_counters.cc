// Access to libFuzzer's inline 8-bit counters, for child_reports.h. Compiled without
// coverage instrumentation (see CMakeLists.txt): an instrumented file that declares the
// section bounds itself gets its own copies of them, and the coverage it registers breaks.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstring>

extern "C" {
__attribute__((weak, visibility("hidden"))) extern uint8_t __start___sancov_cntrs[];
__attribute__((weak, visibility("hidden"))) extern uint8_t __stop___sancov_cntrs[];
}

namespace hilumi::fuzz {

size_t CounterBytes() {
  uint8_t* const start = +__start___sancov_cntrs;
  uint8_t* const stop = +__stop___sancov_cntrs;
  return start != nullptr && stop > start ? static_cast<size_t>(stop - start) : 0;
}

void MergeCountersInto(uint8_t* to) {
  const uint8_t* const counters = +__start___sancov_cntrs;
  for (size_t i = 0; i < CounterBytes(); ++i) to[i] = std::max(to[i], counters[i]);
}

void MergeCounters(const uint8_t* from) {
  uint8_t* const counters = +__start___sancov_cntrs;
  for (size_t i = 0; i < CounterBytes(); ++i) counters[i] = std::max(counters[i], from[i]);
}

}  // namespace hilumi::fuzz
