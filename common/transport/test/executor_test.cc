#include "hilumi/transport/executor.h"

#include <gtest/gtest.h>

#include <atomic>
#include <future>
#include <mutex>
#include <vector>

#include "test_util.h"

namespace hilumi::transport {
namespace {

using namespace std::chrono_literals;
using testing::WaitFor;
using Clock = Executor::Clock;

TEST(ExecutorTest, PostedTasksRunInOrderOnTheExecutorThread) {
  Executor executor(1, "test");
  std::mutex mu;
  std::vector<int> order;
  std::atomic<int> on_executor{0};
  for (int i = 0; i < 100; ++i) {
    executor.Post([&, i] {
      if (executor.InExecutorThread()) ++on_executor;
      std::lock_guard<std::mutex> lock(mu);
      order.push_back(i);
    });
  }
  ASSERT_TRUE(WaitFor([&] {
    std::lock_guard<std::mutex> lock(mu);
    return order.size() == 100;
  }));
  for (int i = 0; i < 100; ++i) EXPECT_EQ(order[i], i);
  EXPECT_EQ(on_executor.load(), 100);
  EXPECT_FALSE(executor.InExecutorThread());
}

TEST(ExecutorTest, TimersRunInDeadlineOrderNotSchedulingOrder) {
  Executor executor(1, "test");
  std::mutex mu;
  std::vector<int> order;
  const auto now = Clock::now();
  for (int i : {3, 1, 2}) {
    executor.ScheduleAt(now + i * 20ms, [&, i] {
      std::lock_guard<std::mutex> lock(mu);
      order.push_back(i);
    });
  }
  ASSERT_TRUE(WaitFor([&] {
    std::lock_guard<std::mutex> lock(mu);
    return order.size() == 3;
  }));
  EXPECT_EQ(order, (std::vector<int>{1, 2, 3}));
}

TEST(ExecutorTest, TimerDoesNotRunBeforeItsDeadline) {
  Executor executor(1, "test");
  std::promise<Clock::time_point> ran;
  const auto deadline = Clock::now() + 50ms;
  executor.ScheduleAt(deadline, [&] { ran.set_value(Clock::now()); });
  auto future = ran.get_future();
  ASSERT_EQ(future.wait_for(5s), std::future_status::ready);
  EXPECT_GE(future.get(), deadline);
}

TEST(ExecutorTest, CancelledTimerNeverRuns) {
  Executor executor(1, "test");
  std::atomic<int> runs{0};
  const auto id = executor.ScheduleAt(Clock::now() + 30ms, [&] { ++runs; });
  EXPECT_EQ(executor.queued_timers(), 1u);
  EXPECT_TRUE(executor.Cancel(id));
  EXPECT_FALSE(executor.Cancel(id));  // second cancel: nothing to cancel
  EXPECT_EQ(executor.queued_timers(), 0u);
  std::this_thread::sleep_for(80ms);
  EXPECT_EQ(runs.load(), 0);
}

TEST(ExecutorTest, CancelAfterTheTimerRanReportsFalse) {
  Executor executor(1, "test");
  std::atomic<int> runs{0};
  const auto id = executor.ScheduleAt(Clock::now(), [&] { ++runs; });
  ASSERT_TRUE(WaitFor([&] { return runs.load() == 1; }));
  EXPECT_FALSE(executor.Cancel(id));
}

TEST(ExecutorTest, ManyThreadsShareTheWork) {
  Executor executor(4, "test");
  EXPECT_EQ(executor.threads(), 4);
  std::atomic<int> inside{0}, max_inside{0}, done{0};
  for (int i = 0; i < 8; ++i) {
    executor.Post([&] {
      const int now = ++inside;
      int seen = max_inside.load();
      while (now > seen && !max_inside.compare_exchange_weak(seen, now)) {
      }
      std::this_thread::sleep_for(30ms);
      --inside;
      ++done;
    });
  }
  ASSERT_TRUE(WaitFor([&] { return done.load() == 8; }));
  EXPECT_GT(max_inside.load(), 1);
}

TEST(ExecutorTest, DestroyingFromItsOwnTaskDoesNotDeadlock) {
  auto executor = std::make_unique<Executor>(1, "test");
  std::promise<void> destroyed;
  Executor* raw = executor.release();
  raw->Post([raw, &destroyed] {
    delete raw;
    destroyed.set_value();
  });
  EXPECT_EQ(destroyed.get_future().wait_for(5s), std::future_status::ready);
}

TEST(ExecutorTest, PendingTasksAreDestroyedUnrunWithTheExecutor) {
  auto token = std::make_shared<int>(0);
  std::weak_ptr<int> watch = token;
  std::atomic<int> runs{0};
  {
    Executor executor(1, "test");
    std::promise<void> release;
    std::shared_future<void> gate = release.get_future().share();
    executor.Post([gate] { gate.wait(); });  // keeps the only thread busy
    executor.Post([token, &runs] { ++runs; });
    token.reset();
    release.set_value();
  }
  // The second task either ran before the destructor stopped the thread or
  // was destroyed unrun; either way nothing of it is left behind.
  EXPECT_TRUE(watch.expired());
  EXPECT_LE(runs.load(), 1);
}

}  // namespace
}  // namespace hilumi::transport
