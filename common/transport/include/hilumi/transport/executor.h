// A small fixed pool of threads that runs a participant's callbacks, with one
// shared timer queue (the "deadline wheel") for every request and lease of the
// participant.
//
// Why: hundreds of simulated stations in one process must not mean hundreds of
// threads, and user code must never run on a DDS middleware thread (a slow
// handler there stalls the receive path of every endpoint of the process).
// Middleware threads only post tasks here; every user callback of a
// Participant runs on its Executor.
//
// Invariants:
// - A task runs exactly once, unless the executor is destroyed first (then it
//   is destroyed unrun). A timer runs at most once; Cancel() before it starts
//   guarantees it never runs.
// - Posting never runs the task inline and never blocks on other tasks.
// - A timer whose deadline is later than the earliest one already queued
//   does not wake any thread (most deadlines are of that kind).
//
// Threading: every method is thread-safe. Tasks run on one of `threads`
// threads, in FIFO order of posting (timers: of their deadline) but
// concurrently when threads > 1. Destroying the executor from one of its own
// tasks is allowed: that thread is detached and ends after the task.
#ifndef HILUMI_TRANSPORT_EXECUTOR_H_
#define HILUMI_TRANSPORT_EXECUTOR_H_

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>

namespace hilumi::transport {

class Executor {
 public:
  using Task = std::function<void()>;
  using Clock = std::chrono::steady_clock;
  using TimerId = uint64_t;

  // `threads` in 1..64; `name` labels the threads (shown by top -H, gdb).
  Executor(int threads, std::string name);
  ~Executor();
  Executor(const Executor&) = delete;
  Executor& operator=(const Executor&) = delete;

  // Stops the threads (joining all but the calling one, if it is one of
  // them) and drops every task and timer not yet started. Idempotent; the
  // destructor calls it. After it, Post() and ScheduleAt() queue tasks that
  // never run. For owners whose tasks may still reach the executor through
  // them while it stops (ParticipantCore): the object stays valid meanwhile.
  void Shutdown();

  // Runs `task` soon on an executor thread.
  void Post(Task task);

  // Runs `task` at `when` (or soon, if that has passed). Returns an id for Cancel().
  TimerId ScheduleAt(Clock::time_point when, Task task);

  // True if the timer had not started and now never will; false if it ran,
  // is running or was never scheduled.
  bool Cancel(TimerId id);

  // True if the calling thread is one of this executor's threads.
  bool InExecutorThread() const;

  int threads() const;
  // Tasks and timers not yet started (for tests and metrics).
  size_t queued_tasks() const;
  size_t queued_timers() const;

 private:
  struct State;
  std::shared_ptr<State> state_;
};

}  // namespace hilumi::transport

#endif  // HILUMI_TRANSPORT_EXECUTOR_H_
