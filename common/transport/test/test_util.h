// Helpers shared by the transport tests.
#ifndef HILUMI_TRANSPORT_TEST_TEST_UTIL_H_
#define HILUMI_TRANSPORT_TEST_TEST_UTIL_H_

#include <chrono>
#include <functional>
#include <thread>

namespace hilumi::transport::testing {

// Polls `done` every 5 ms until it holds or `timeout` passes.
inline bool WaitFor(const std::function<bool()>& done,
                    std::chrono::milliseconds timeout = std::chrono::seconds(10)) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  while (!done()) {
    if (std::chrono::steady_clock::now() >= end) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return true;
}

}  // namespace hilumi::transport::testing

#endif  // HILUMI_TRANSPORT_TEST_TEST_UTIL_H_
