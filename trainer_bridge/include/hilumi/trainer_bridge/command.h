// Running an external trainer (`trainer: {kind: command}`): a command template whose
// {name} placeholders are replaced by shell-quoted values, run with /bin/sh -c in its own
// process group, stdout and stderr appended to a log file. When its time limit passes (or
// `cancel` is set) the group gets SIGTERM and, 10 s later, SIGKILL; whatever the command
// leaves running in its group when it exits is stopped the same way, so no trainer
// outlives its step.
// Threading: free functions; RunCommand blocks the calling thread.
#ifndef HILUMI_TRAINER_BRIDGE_COMMAND_H_
#define HILUMI_TRAINER_BRIDGE_COMMAND_H_

#include <atomic>
#include <cstdint>
#include <map>
#include <string>

#include "hilumi/base/status.h"

namespace hilumi::trainer_bridge {

// '...' quoting for /bin/sh.
std::string ShellQuote(const std::string& value);

// Replaces every {name} by ShellQuote(values[name]); an unknown {name} is an error naming
// it (a typo in a template must not run a command with a hole in it). "{{" is a literal {.
Result<std::string> ExpandTemplate(const std::string& command,
                                   const std::map<std::string, std::string>& values);

struct CommandOutcome {
  int exit_code = -1;  // when it exited
  int signal = 0;      // when a signal ended it
  bool timed_out = false;
  double seconds = 0;
};

// Runs `command` (already expanded) and waits for it, at most `time_limit_s`. The log gets
// a header line with the command and a footer with the outcome. `cancel` (optional) stops
// it early like a timeout. An exit status other than 0, a signal or a timeout is an error
// that names the log file and its last lines.
Result<CommandOutcome> RunCommand(const std::string& command, const std::string& log_path,
                                  int64_t time_limit_s, const std::atomic<bool>* cancel = nullptr);

}  // namespace hilumi::trainer_bridge

#endif  // HILUMI_TRAINER_BRIDGE_COMMAND_H_
