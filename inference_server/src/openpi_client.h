// Websocket connections to one openpi policy server (Boost.Beast), and a pool
// that runs many calls over several connections at once.
//
// An OpenpiConnection is one websocket connection, opened on demand. Opening
// means: resolve, TCP connect, websocket handshake (with the Api-Key header
// when a key is set) and reading the server's binary metadata frame, which
// must be a msgpack map; all of it within connect_timeout. A Call() sends one
// binary frame and waits at most request_timeout for the one reply frame; a
// text frame is the server's error message. Any failed call closes the
// connection, so that a late reply is never taken for the next call's; the
// next Call() reconnects. Before a call an idle connection that has become
// readable (the server closed it, or pinged it) is reopened rather than used.
// After a failed open, the next open waits reconnect_initial, doubling up to
// reconnect_max; a call that would have to wait longer than connect_timeout
// for that fails at once with UNAVAILABLE naming the last failure.
//
// Error codes: UNAVAILABLE (refused, reset, closed, declined upgrade),
// DEADLINE_EXCEEDED (a deadline passed), INTERNAL (a text error frame from the
// server, a bad metadata frame, a websocket protocol error). Messages name the
// server's url, the step and the cause.
//
// Threading: an OpenpiConnection is used by one thread at a time. An
// OpenpiPool owns one connection and one worker thread per connection;
// CallAll() may be called from any thread (concurrent calls are serialised).
#ifndef HILUMI_INFERENCE_SRC_OPENPI_CLIENT_H_
#define HILUMI_INFERENCE_SRC_OPENPI_CLIENT_H_

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "hilumi/base/status.h"

namespace hilumi::inference::internal {

// A ws:// url taken apart.
struct WsUrl {
  std::string url;     // as given
  std::string host;    // name or address (IPv6 without brackets)
  uint16_t port = 80;  // from the url, 80 if it names none
  std::string target;  // path and query, "/" if none
};

// INVALID_ARGUMENT unless `url` is ws://host[:port][/path] (wss:// is named
// as unsupported).
Result<WsUrl> ParseWsUrl(std::string_view url);

struct ConnectionOptions {
  WsUrl server;                                      // where the openpi server listens
  std::string api_key;                               // "" = no Authorization header
  std::chrono::milliseconds connect_timeout{3000};   // resolve + connect + handshake + metadata
  std::chrono::milliseconds request_timeout{5000};   // one call: send to whole reply
  std::chrono::milliseconds reconnect_initial{100};  // first wait after a failed open
  std::chrono::milliseconds reconnect_max{5000};     // the wait doubles up to this
};

class OpenpiConnection {
 public:
  // Does not connect; Open() or the first Call() does.
  explicit OpenpiConnection(ConnectionOptions options);
  ~OpenpiConnection();  // sends a close frame (waiting at most 100 ms) if open
  OpenpiConnection(const OpenpiConnection&) = delete;
  OpenpiConnection& operator=(const OpenpiConnection&) = delete;

  // Opens the connection unless it is open (subject to the reconnect backoff).
  Status Open();
  // Sends `request` (msgpack bytes) and returns the reply's msgpack bytes.
  Result<std::string> Call(std::string_view request);
  // Sends a close frame (waiting at most 100 ms) and closes; Call() reopens.
  void Close();
  bool is_open() const;
  // How many times the connection has been opened successfully.
  uint64_t opens() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

class OpenpiPool {
 public:
  // One call of CallAll: the request bytes and the group (PolicyRequest) it
  // belongs to. Once a call of a group fails, its calls not yet sent are not
  // sent (their result is the same error).
  struct CallSpec {
    const std::string* request;
    size_t group;
  };

  // Opens `connections` connections at once and fails (naming the first
  // failure) unless all of them receive the metadata frame.
  static Result<std::unique_ptr<OpenpiPool>> Create(const ConnectionOptions& options,
                                                    uint32_t connections);
  ~OpenpiPool();  // stops the workers after their call in flight, closes the connections
  OpenpiPool(const OpenpiPool&) = delete;
  OpenpiPool& operator=(const OpenpiPool&) = delete;

  // Runs every call, each on whichever connection is free first; returns one
  // result per call, in order. Blocks until all have finished.
  std::vector<Result<std::string>> CallAll(std::span<const CallSpec> calls);

  // Successful opens over all connections (the initial ones included).
  uint64_t opens() const;
  // Called (on a worker thread) after each call of CallAll ends, either way.
  void SetProgressHook(std::function<void()> hook);

 private:
  OpenpiPool() = default;
  void Work(size_t worker);

  std::vector<std::unique_ptr<OpenpiConnection>> connections_;
  std::vector<std::thread> workers_;
  std::mutex call_mutex_;  // one CallAll at a time

  mutable std::mutex mutex_;  // guards everything below
  std::condition_variable work_cv_;
  std::condition_variable done_cv_;
  bool stop_ = false;
  std::vector<std::optional<Status>> opened_;  // per worker, its first Open()
  std::span<const CallSpec> calls_;
  size_t next_call_ = 0;
  size_t unfinished_ = 0;
  std::vector<std::optional<Result<std::string>>> results_;
  std::map<size_t, Status> failed_groups_;
  std::function<void()> progress_;
};

}  // namespace hilumi::inference::internal

#endif  // HILUMI_INFERENCE_SRC_OPENPI_CLIENT_H_
