#include "hilumi/trainer_bridge/command.h"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <thread>

#include "hilumi/base/file_util.h"

extern char** environ;

namespace hilumi::trainer_bridge {

std::string ShellQuote(const std::string& value) {
  std::string out = "'";
  for (char c : value) {
    if (c == '\'') {
      out += "'\\''";
    } else {
      out += c;
    }
  }
  return out + "'";
}

Result<std::string> ExpandTemplate(const std::string& command,
                                   const std::map<std::string, std::string>& values) {
  std::string out;
  for (size_t i = 0; i < command.size(); ++i) {
    const char c = command[i];
    if (c == '{' && i + 1 < command.size() && command[i + 1] == '{') {
      out += '{';
      ++i;
      continue;
    }
    if (c == '}' && i + 1 < command.size() && command[i + 1] == '}') {
      out += '}';
      ++i;
      continue;
    }
    if (c != '{') {
      out += c;
      continue;
    }
    const size_t end = command.find('}', i);
    if (end == std::string::npos) {
      return InvalidArgumentError("command template: '{' at offset " + std::to_string(i) +
                                  " is not closed (write {{ for a literal brace)");
    }
    const std::string name = command.substr(i + 1, end - i - 1);
    const auto it = values.find(name);
    if (it == values.end()) {
      std::string known;
      for (const auto& [k, v] : values) known += (known.empty() ? "" : ", ") + k;
      return InvalidArgumentError("command template: unknown placeholder {" + name +
                                  "}; known: " + known);
    }
    out += ShellQuote(it->second);
    i = end;
  }
  return out;
}

namespace {

std::string LastLines(const std::string& path, size_t lines) {
  auto text = ReadFileBytes(path, 64u << 20);
  if (!text.ok()) return "";
  const std::string& t = *text;
  size_t pos = t.size();
  size_t seen = 0;
  while (pos > 0) {
    --pos;
    if (t[pos] == '\n' && pos + 1 < t.size() && ++seen > lines) {
      ++pos;
      break;
    }
  }
  return t.substr(pos);
}

void AppendLine(int fd, const std::string& line) {
  const std::string l = line + "\n";
  if (::write(fd, l.data(), l.size()) < 0) {
    // The log is best effort: the outcome is also returned.
  }
}

}  // namespace

Result<CommandOutcome> RunCommand(const std::string& command, const std::string& log_path,
                                  int64_t time_limit_s, const std::atomic<bool>* cancel) {
  const int log = ::open(log_path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (log < 0) return ErrnoStatus(errno, "open log " + log_path);
  AppendLine(log, "$ " + command);
  posix_spawn_file_actions_t files;
  posix_spawn_file_actions_init(&files);
  posix_spawn_file_actions_addopen(&files, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_adddup2(&files, log, STDOUT_FILENO);
  posix_spawn_file_actions_adddup2(&files, log, STDERR_FILENO);
  posix_spawnattr_t attr;
  posix_spawnattr_init(&attr);
  posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETPGROUP | POSIX_SPAWN_SETSIGMASK);
  posix_spawnattr_setpgroup(&attr, 0);  // its own group, so a timeout kills all it started
  sigset_t none;
  sigemptyset(&none);
  posix_spawnattr_setsigmask(&attr, &none);
  const char* argv[] = {"/bin/sh", "-c", command.c_str(), nullptr};
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, "/bin/sh", &files, &attr, const_cast<char**>(argv), environ);
  posix_spawn_file_actions_destroy(&files);
  posix_spawnattr_destroy(&attr);
  if (rc != 0) {
    ::close(log);
    return ErrnoStatus(rc, "start /bin/sh for the trainer command");
  }
  const auto start = std::chrono::steady_clock::now();
  CommandOutcome out;
  int status = 0;
  bool reaped = false;
  bool terminated = false;
  std::chrono::steady_clock::time_point term_at;
  // Until the shell is reaped and nothing is left in its process group: a timeout or a
  // cancel sends the group SIGTERM and, 10 s later, SIGKILL; whatever the command left
  // running in its group when it exited is stopped the same way.
  while (true) {
    if (!reaped) {
      const pid_t w = ::waitpid(pid, &status, WNOHANG);
      if (w == pid) {
        reaped = true;
        out.seconds =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      } else if (w < 0 && errno != EINTR) {
        ::close(log);
        ::kill(-pid, SIGKILL);
        return ErrnoStatus(errno, "wait for the trainer command");
      }
    }
    const bool group_left = ::kill(-pid, 0) == 0;
    if (reaped && !group_left) break;
    const auto now = std::chrono::steady_clock::now();
    // A member that is only a zombie nobody reaps (an orphan under a PID 1 that does not
    // reap) still counts as present; 5 s after SIGKILL the group is taken for gone.
    if (reaped && terminated && now - term_at >= std::chrono::seconds(15)) break;
    const bool stop =
        (cancel != nullptr && cancel->load()) || now - start >= std::chrono::seconds(time_limit_s);
    if ((stop || reaped) && !terminated) {
      out.timed_out = !reaped;
      terminated = true;
      term_at = now;
      if (reaped) AppendLine(log, "# the command exited; stopping what it left running");
      ::kill(-pid, SIGTERM);
    } else if (terminated && now - term_at >= std::chrono::seconds(10)) {
      ::kill(-pid, SIGKILL);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  if (WIFEXITED(status)) out.exit_code = WEXITSTATUS(status);
  if (WIFSIGNALED(status)) out.signal = WTERMSIG(status);
  char footer[160];
  std::snprintf(footer, sizeof footer, "# exit %d, signal %d, %s after %.1f s", out.exit_code,
                out.signal, out.timed_out ? "stopped (time limit or cancel)" : "ended",
                out.seconds);
  AppendLine(log, footer);
  ::close(log);
  if (out.timed_out) {
    return DeadlineExceededError("the trainer command was stopped after " +
                                 std::to_string(static_cast<int64_t>(out.seconds)) +
                                 " s (time limit " + std::to_string(time_limit_s) +
                                 " s or cancelled); log " + log_path);
  }
  if (out.signal != 0 || out.exit_code != 0) {
    return InternalError("the trainer command " +
                         (out.signal != 0 ? "was killed by signal " + std::to_string(out.signal)
                                          : "exited with status " + std::to_string(out.exit_code)) +
                         "; log " + log_path + ", its end:\n" + LastLines(log_path, 8));
  }
  return out;
}

}  // namespace hilumi::trainer_bridge
