// Support for fuzzing code that runs in the episode reader's child process
// (hilumi/dataset/hdf5_episode.h, IsolatedReaderHooks).
//
// Coverage: libFuzzer counts coverage in its own process; the child's counts would be lost.
// The child copies its inline 8-bit counters into shared memory before it exits, and the
// harness merges them into its own after each call, so the fuzzer is guided by what the
// child executed.
// Sanitizer reports: the child's stderr goes to a memory file. After each call the harness
// reads it. A report whose faulting frame and whose memory both belong to libhdf5 is a bug
// of libhdf5, which the sandbox contains (the parent reports the file as corrupt); it is
// counted and printed at exit (HILUMI_FUZZ_SHOW_CONTAINED=1 prints each). Any other report (hilumi
// code, or hilumi memory misused by a library) makes the harness abort, so libFuzzer keeps the
// input as a crash.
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
               "libhdf5 memory errors contained there\n",
               State().calls, static_cast<unsigned long long>(*State().children),
               State().contained_hdf5_reports);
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
  hooks.child_start = ChildStart;
  hooks.child_exit = ChildExit;
  hooks.deadline_ms = deadline_ms;
  hilumi::dataset::SetIsolatedReaderHooks(hooks);
  std::atexit(PrintSummary);
}

// The first frame of the report section starting at `from` that is not in this binary's
// sanitizer runtime. Runtime frames (interceptors such as memcpy or strdup, malloc) are in
// this binary but have no source location: "in strdup (/.../hilumi_fuzz_episode+0x108a85)".
// hilumi's own frames carry one ("/.../hdf5_util.cc:199:25"); libraries' frames name their
// module ("(/lib/x86_64-linux-gnu/libhdf5_serial.so.103+0x18431d)").
inline std::string FirstRealFrame(const std::string& report, size_t from) {
  std::istringstream in(report.substr(from));
  std::string line;
  while (std::getline(in, line)) {
    if (line.find("    #") != 0) continue;
    const bool runtime =
        line.find("/hilumi_fuzz_") != std::string::npos && line.find("+0x") != std::string::npos;
    if (!runtime) return line;
  }
  return "";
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
  const size_t error = report.find("ERROR: AddressSanitizer");
  bool contained = false;
  if (error != std::string::npos) {
    const std::string fault = FirstRealFrame(report, error);
    const size_t owner = std::min(report.find("allocated by thread", error),
                                  report.find("is located in stack of thread", error));
    const std::string memory = owner == std::string::npos ? "" : FirstRealFrame(report, owner);
    contained = fault.find("libhdf5") != std::string::npos &&
                (memory.empty() || memory.find("libhdf5") != std::string::npos);
  }
  if (contained) {
    ++s.contained_hdf5_reports;
    if (std::getenv("HILUMI_FUZZ_SHOW_CONTAINED") != nullptr) {  // for triage by hand
      const size_t summary = report.find("SUMMARY: AddressSanitizer", error);
      std::fprintf(stderr, "hilumi fuzz: contained: %s | %s\n",
                   report.substr(summary, report.find('\n', summary) - summary).c_str(),
                   FirstRealFrame(report, error).c_str());
    }
    return;
  }
  std::fprintf(stderr, "hilumi fuzz: the reader's child process reported:\n%s\n", report.c_str());
  std::abort();
}

}  // namespace hilumi::fuzz

#endif  // HILUMI_TESTS_FUZZ_CHILD_REPORTS_H_
