#include "hilumi/transport/executor.h"

#include <pthread.h>

#include <algorithm>
#include <condition_variable>
#include <deque>
#include <map>
#include <mutex>
#include <thread>
#include <unordered_map>
#include <utility>
#include <vector>

namespace hilumi::transport {

struct Executor::State {
  mutable std::mutex mutex;
  std::condition_variable cv;
  std::deque<Task> tasks;
  // Ordered by (deadline, id): the earliest timer is begin().
  std::map<std::pair<Clock::time_point, TimerId>, Task> timers;
  std::unordered_map<TimerId, Clock::time_point> timer_deadlines;
  TimerId next_timer = 1;
  bool stopping = false;
  std::vector<std::thread> threads;
};

namespace {

// The executor whose task the current thread is running, if any.
thread_local const void* current_executor = nullptr;

}  // namespace

Executor::Executor(int threads, std::string name) : state_(std::make_shared<State>()) {
  threads = std::clamp(threads, 1, 64);
  for (int i = 0; i < threads; ++i) {
    state_->threads.emplace_back([state = state_] {
      current_executor = state.get();
      std::unique_lock<std::mutex> lock(state->mutex);
      while (!state->stopping) {
        Task task;
        if (!state->tasks.empty()) {
          task = std::move(state->tasks.front());
          state->tasks.pop_front();
        } else if (!state->timers.empty() && state->timers.begin()->first.first <= Clock::now()) {
          auto it = state->timers.begin();
          task = std::move(it->second);
          state->timer_deadlines.erase(it->first.second);
          state->timers.erase(it);
        } else if (state->timers.empty()) {
          state->cv.wait(lock);
          continue;
        } else {
          // A copy: Cancel() may erase that timer (and its key) while we wait.
          const Clock::time_point until = state->timers.begin()->first.first;
          state->cv.wait_until(lock, until);
          continue;
        }
        lock.unlock();
        task();
        task = nullptr;  // destroy captures outside the lock
        lock.lock();
      }
    });
    std::string label = (name + "-" + std::to_string(i)).substr(0, 15);
    pthread_setname_np(state_->threads.back().native_handle(), label.c_str());
  }
}

Executor::~Executor() { Shutdown(); }

void Executor::Shutdown() {
  {
    std::lock_guard<std::mutex> lock(state_->mutex);
    if (state_->stopping) return;
    state_->stopping = true;
  }
  state_->cv.notify_all();
  for (std::thread& t : state_->threads) {
    if (t.get_id() == std::this_thread::get_id()) {
      t.detach();  // destroyed from its own task: the thread ends after it
    } else {
      t.join();
    }
  }
}

void Executor::Post(Task task) {
  // Notified under the lock: once it is released the task may run, and the
  // task may destroy this executor (allowed), so nothing here may touch
  // `this` after that.
  std::lock_guard<std::mutex> lock(state_->mutex);
  state_->tasks.push_back(std::move(task));
  state_->cv.notify_one();
}

Executor::TimerId Executor::ScheduleAt(Clock::time_point when, Task task) {
  std::lock_guard<std::mutex> lock(state_->mutex);  // held while notifying, as in Post()
  const TimerId id = state_->next_timer++;
  const bool earliest = state_->timers.empty() || when < state_->timers.begin()->first.first;
  state_->timers.emplace(std::make_pair(when, id), std::move(task));
  state_->timer_deadlines.emplace(id, when);
  // Threads already wait until an earlier deadline; only a new earliest one
  // needs to wake somebody.
  if (earliest) state_->cv.notify_one();
  return id;
}

bool Executor::Cancel(TimerId id) {
  Task doomed;
  {
    std::lock_guard<std::mutex> lock(state_->mutex);
    auto it = state_->timer_deadlines.find(id);
    if (it == state_->timer_deadlines.end()) return false;
    auto timer = state_->timers.find(std::make_pair(it->second, id));
    doomed = std::move(timer->second);
    state_->timers.erase(timer);
    state_->timer_deadlines.erase(it);
  }
  return true;  // `doomed` is destroyed here, outside the lock
}

bool Executor::InExecutorThread() const { return current_executor == state_.get(); }

int Executor::threads() const { return static_cast<int>(state_->threads.size()); }

size_t Executor::queued_tasks() const {
  std::lock_guard<std::mutex> lock(state_->mutex);
  return state_->tasks.size();
}

size_t Executor::queued_timers() const {
  std::lock_guard<std::mutex> lock(state_->mutex);
  return state_->timers.size();
}

}  // namespace hilumi::transport
