// Progress display for long CLI work.
//
// On a terminal (stderr is a TTY) it redraws one line: a bar, done/total and
// a rate. Otherwise (logs, CI) it prints a plain line at every 10% and at the
// end, so logs stay readable. The rate is done / time since construction, so
// construct it when the work starts (not after the first item).
// Threading: one thread.
#ifndef HILUMI_CLI_PROGRESS_H_
#define HILUMI_CLI_PROGRESS_H_

#include <chrono>
#include <cstddef>
#include <string>

namespace hilumi::cli {

class Progress {
 public:
  Progress(std::string label, size_t total, std::string unit);
  // Marks `done` items finished; `note` is shown after the counts.
  void Update(size_t done, const std::string& note = "");
  // Ends the line (terminal) or prints the final count.
  void Finish(const std::string& note = "");

 private:
  std::string label_;
  size_t total_;
  std::string unit_;
  bool tty_;
  size_t last_decile_ = 0;
  std::chrono::steady_clock::time_point start_;
  bool finished_ = false;
};

}  // namespace hilumi::cli

#endif  // HILUMI_CLI_PROGRESS_H_
