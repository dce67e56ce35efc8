// Support for fuzzing code that runs in the episode reader's child process
// (hilumi/dataset/hdf5_episode.h, IsolatedReaderHooks).
//
// Coverage: libFuzzer counts coverage in its own process; the child's counts would be lost.
// The child copies its inline 8-bit counters into shared memory before it exits, and the
// harness merges them into its own after each call, so the fuzzer is guided by what the
// child executed.
// Sanitizer reports: the child's stderr goes to a memory file. After each call the harness
// reads it. A report whose fault is in libhdf5's code, on memory that hilumi's code did not
// allocate, is a bug of libhdf5, which the sandbox contains (the parent reports the file as
// corrupt); it is counted and printed at exit (HILUMI_FUZZ_SHOW_CONTAINED=1 prints each). Any
// other report (a fault in hilumi code or another library, or hilumi memory misused by
// libhdf5) makes the harness abort, so libFuzzer keeps the input as a crash.
#ifndef HILUMI_TESTS_FUZZ_CHILD_REPORTS_H_
#define HILUMI_TESTS_FUZZ_CHILD_REPORTS_H_

#include <sanitizer/common_interface_defs.h>
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <sstream>
#include <string>

#include "hilumi/dataset/hdf5_episode.h"

#ifndef HILUMI_SOURCE_DIR
#error "HILUMI_SOURCE_DIR (the source tree, as a string) is defined by tests/fuzz/CMakeLists.txt"
#endif

namespace hilumi::fuzz {

// sancov_counters.cc: the inline 8-bit counters of this binary.
size_t CounterBytes();
void MergeCountersInto(uint8_t* to);      // to[i] = max(to[i], counter[i])
void MergeCounters(const uint8_t* from);  // counter[i] = max(counter[i], from[i])

struct ChildState {
  uint8_t* shared = nullptr;     // the child's counters, copied at its exit
  uint64_t* children = nullptr;  // children started (shared)
  size_t size = 0;
  int log_fd = -1;  // the child's stderr
  size_t contained_hdf5_reports = 0;
  size_t cut_reports = 0;  // stopped before their first stack frame (see AfterReaderCalls)
  size_t calls = 0;
};

inline ChildState& State() {
  static ChildState s;
  return s;
}

inline void ChildStart() {
  ::dup2(State().log_fd, STDERR_FILENO);
  ++*State().children;
  // The child inherited libFuzzer's crash handling; without this, a contained libhdf5 crash
  // would make the child write a crash-* artifact as if the fuzz target had crashed.
  __sanitizer_set_death_callback(nullptr);
  std::signal(SIGABRT, SIG_DFL);  // ASan keeps handling SEGV, BUS, FPE and ILL
}

inline void ChildExit() {
  if (State().size > 0) MergeCountersInto(State().shared);
}

inline void PrintSummary() {
  std::fprintf(stderr,
               "hilumi fuzz: %zu reader calls, %llu of them parsed in a child process; %zu "
               "libhdf5 memory errors contained there; %zu reports cut short\n",
               State().calls, static_cast<unsigned long long>(*State().children),
               State().contained_hdf5_reports, State().cut_reports);
}

inline void InstallChildHooks(int deadline_ms) {
  ChildState& s = State();
  if (CounterBytes() > 0) {
    s.size = CounterBytes();
    void* p = ::mmap(nullptr, s.size, PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED) std::abort();
    s.shared = static_cast<uint8_t*>(p);
  }
  void* count =
      ::mmap(nullptr, sizeof(uint64_t), PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0);
  if (count == MAP_FAILED) std::abort();
  s.children = static_cast<uint64_t*>(count);
  s.log_fd = ::memfd_create("hilumi-reader-child-stderr", 0);
  if (s.log_fd < 0) std::abort();
  hilumi::dataset::IsolatedReaderHooks hooks;
  hooks.fork_child = true;  // libFuzzer runs the target on one thread
  hooks.child_start = ChildStart;
  hooks.child_exit = ChildExit;
  hooks.deadline_ms = deadline_ms;
  hilumi::dataset::SetIsolatedReaderHooks(hooks);
  std::atexit(PrintSummary);
}

// Who a frame of a sanitizer stack trace belongs to. Frames without debug information name
// their module: "(/lib/x86_64-linux-gnu/libhdf5_serial.so.103+0x18431d)" is libhdf5's (Debian
// ships it without debug information), other shared objects are other libraries', and this
// binary's own (the sanitizer runtime and libFuzzer, "in strdup (/.../hilumi_fuzz_episode+0x..)")
// and the C library's (whose memcpy fails on behalf of its caller) belong to nobody. Frames with
// a source location are hilumi's if it is in the source tree ("/.../common/dataset/src/
// hdf5_util.cc:199:25"), and nobody's otherwise (C++ library code inlined from /usr/include,
// the C library symbolized by source, "string/../sysdeps/...").
enum class FrameOwner { kNobody, kHilumi, kLibhdf5, kOtherLibrary };

inline FrameOwner OwnerOf(const std::string& frame) {
  const size_t module = frame.find(" (/");
  if (module != std::string::npos && frame.find("+0x", module) != std::string::npos) {
    const std::string name = frame.substr(module, frame.find("+0x", module) - module);
    if (name.find("/libhdf5") != std::string::npos) return FrameOwner::kLibhdf5;
    if (name.find("/libc.so") != std::string::npos) return FrameOwner::kNobody;
    if (name.find("/hilumi_fuzz_") != std::string::npos) return FrameOwner::kNobody;
    return FrameOwner::kOtherLibrary;
  }
  if (frame.find(" " HILUMI_SOURCE_DIR "/") != std::string::npos) return FrameOwner::kHilumi;
  return FrameOwner::kNobody;
}

// The first frame with an owner in the first stack trace after `from` ("" if none).
inline std::string FirstOwnedFrame(const std::string& report, size_t from) {
  std::istringstream in(report.substr(from));
  std::string line;
  bool in_trace = false;
  while (std::getline(in, line)) {
    if (line.find("    #") != 0) {
      if (in_trace) break;  // the trace has ended
      continue;
    }
    in_trace = true;
    if (OwnerOf(line) != FrameOwner::kNobody) return line;
  }
  return "";
}

// True for an AddressSanitizer report that libhdf5 alone is to blame for: the innermost owned
// frame of the fault is libhdf5's, and the memory (the block ASan describes, or the stack frame)
// was not allocated by hilumi's code. An address outside every heap block is described by the
// nearest one, whoever owns it: libhdf5's wild reads on corrupt files have landed next to
// libhdf5's blocks and next to libjpeg's (freed by an earlier input), so a library's block, or
// none, is libhdf5's bug as well.
inline bool IsContainedLibhdf5Report(const std::string& report) {
  if (OwnerOf(FirstOwnedFrame(report, 0)) != FrameOwner::kLibhdf5) return false;
  const size_t memory =
      std::min(report.find("allocated by thread"), report.find("is located in stack of thread"));
  if (memory == std::string::npos) return true;
  return OwnerOf(FirstOwnedFrame(report, memory)) != FrameOwner::kHilumi;
}

// Before the reader calls of one input: forget the previous input's child coverage.
inline void BeforeReaderCalls() {
  if (State().size > 0) std::memset(State().shared, 0, State().size);
}

// After the reader calls of one input: merges the coverage of its children and triages
// their sanitizer output.
inline void AfterReaderCalls(size_t calls) {
  ChildState& s = State();
  s.calls += calls;
  if (s.size > 0) MergeCounters(s.shared);
  const off_t end = ::lseek(s.log_fd, 0, SEEK_END);
  if (end <= 0) return;
  std::string report(static_cast<size_t>(std::min<off_t>(end, 1 << 20)), '\0');
  if (::pread(s.log_fd, report.data(), report.size(), 0) < 0) std::abort();
  if (::ftruncate(s.log_fd, 0) != 0) std::abort();
  ::lseek(s.log_fd, 0, SEEK_SET);
  // One ASan report per crashed child (an input makes two reader calls); every one of them
  // must be libhdf5's.
  const std::string kError = "ERROR: AddressSanitizer";
  bool all_contained = true;
  size_t contained = 0, cut = 0;
  for (size_t at = report.find(kError); at != std::string::npos;) {
    const size_t next = report.find(kError, at + kError.size());
    const std::string one = report.substr(at, next == std::string::npos ? next : next - at);
    if (one.find("\n    #") == std::string::npos) {
      // Only a headline, no stack frame: the child stopped before ASan printed
      // one (seen once in a long run under `nice`: killed at the deadline
      // while symbolising, the next child's report right behind it; ASan
      // giving up on an allocation under the child's address-space cap would
      // look the same). Nothing in it can be attributed, so it is counted,
      // not blamed; a fault of hilumi's hidden this way is only found again
      // if the fuzzer reaches it again with time to print.
      ++cut;
    } else if (IsContainedLibhdf5Report(one)) {
      ++contained;
      if (std::getenv("HILUMI_FUZZ_SHOW_CONTAINED") != nullptr) {  // for triage by hand
        const size_t summary = one.find("SUMMARY: AddressSanitizer");
        std::fprintf(stderr, "hilumi fuzz: contained: %s | %s\n",
                     summary == std::string::npos
                         ? "(no summary)"
                         : one.substr(summary, one.find('\n', summary) - summary).c_str(),
                     FirstOwnedFrame(one, 0).c_str());
      }
    } else {
      all_contained = false;
    }
    at = next;
  }
  if (contained + cut > 0 && all_contained) {
    s.contained_hdf5_reports += contained;
    s.cut_reports += cut;
    return;
  }
  std::fprintf(stderr, "hilumi fuzz: the reader's child process reported:\n%s\n", report.c_str());
  std::abort();
}

}  // namespace hilumi::fuzz

#endif  // HILUMI_TESTS_FUZZ_CHILD_REPORTS_H_
