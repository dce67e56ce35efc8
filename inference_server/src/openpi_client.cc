#include "openpi_client.h"

#include <poll.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <charconv>
#include <utility>

#include "msgpack_numpy.h"

namespace hilumi::inference::internal {
namespace {

namespace beast = boost::beast;
namespace http = boost::beast::http;
namespace websocket = boost::beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using Clock = std::chrono::steady_clock;

constexpr size_t kMaxMessageBytes = 64 << 20;  // far above any metadata or action reply
constexpr size_t kMaxQuotedText = 1000;        // of a server's error message
constexpr auto kCloseWait = std::chrono::milliseconds(100);

// "250" for 250 ms.
std::string Ms(Clock::duration d) {
  return std::to_string(std::chrono::duration_cast<std::chrono::milliseconds>(d).count());
}

// A Python traceback ends with the exception, so a long message keeps its end.
std::string Quote(std::string_view text) {
  if (text.size() <= kMaxQuotedText) return std::string(text);
  return "..." + std::string(text.substr(text.size() - kMaxQuotedText));
}

// Resolves `host`, giving up at `deadline`. getaddrinfo cannot be cancelled,
// so a name is resolved on a detached thread that may outlive a missed deadline.
Result<std::vector<tcp::endpoint>> Resolve(const WsUrl& url, Clock::time_point deadline) {
  boost::system::error_code ec;
  const net::ip::address address = net::ip::make_address(url.host, ec);
  if (!ec) return std::vector<tcp::endpoint>{tcp::endpoint(address, url.port)};
  struct Shared {
    std::mutex mutex;
    std::condition_variable cv;
    bool done = false;
    std::vector<tcp::endpoint> endpoints;
    std::string error;
  };
  auto shared = std::make_shared<Shared>();
  try {
    std::thread([shared, host = url.host, port = std::to_string(url.port)] {
      net::io_context ioc;
      tcp::resolver resolver(ioc);
      boost::system::error_code e;
      const auto results = resolver.resolve(host, port, e);
      std::lock_guard<std::mutex> lock(shared->mutex);
      if (e) shared->error = e.message();
      for (const auto& r : results) shared->endpoints.push_back(r.endpoint());
      shared->done = true;
      shared->cv.notify_all();
    }).detach();
  } catch (const std::system_error& e) {
    return UnavailableError(url.url + ": cannot start a resolver thread: " + e.what());
  }
  std::unique_lock<std::mutex> lock(shared->mutex);
  if (!shared->cv.wait_until(lock, deadline, [&] { return shared->done; })) {
    return DeadlineExceededError(url.url + ": resolving " + url.host + " missed its deadline");
  }
  if (!shared->error.empty() || shared->endpoints.empty()) {
    return UnavailableError(url.url + ": cannot resolve " + url.host + ": " + shared->error);
  }
  return shared->endpoints;
}

}  // namespace

Result<WsUrl> ParseWsUrl(std::string_view url) {
  const std::string bad = "url '" + std::string(url) + "'";
  if (url.starts_with("wss://")) {
    return InvalidArgumentError(bad + ": wss:// (TLS) is not supported, use ws://");
  }
  if (!url.starts_with("ws://")) return InvalidArgumentError(bad + " does not start with ws://");
  WsUrl out;
  out.url = std::string(url);
  std::string_view rest = url.substr(5);
  const size_t slash = rest.find('/');
  out.target = slash == std::string_view::npos ? "/" : std::string(rest.substr(slash));
  std::string_view authority = rest.substr(0, slash);
  std::string_view port;
  if (authority.starts_with('[')) {  // [IPv6]:port
    const size_t close = authority.find(']');
    if (close == std::string_view::npos) return InvalidArgumentError(bad + ": unclosed '['");
    out.host = std::string(authority.substr(1, close - 1));
    std::string_view after = authority.substr(close + 1);
    if (!after.empty() && !after.starts_with(':')) {
      return InvalidArgumentError(bad + ": expected ':' after ']'");
    }
    if (!after.empty()) port = after.substr(1);
  } else {
    const size_t colon = authority.find(':');
    out.host = std::string(authority.substr(0, colon));
    if (colon != std::string_view::npos) port = authority.substr(colon + 1);
    if (colon != std::string_view::npos && port.empty()) {
      return InvalidArgumentError(bad + ": empty port");
    }
  }
  if (out.host.empty() || out.host.find('@') != std::string::npos) {
    return InvalidArgumentError(bad + ": expected ws://host[:port][/path]");
  }
  if (!port.empty()) {
    unsigned value = 0;
    const auto [end, ec] = std::from_chars(port.data(), port.data() + port.size(), value);
    if (ec != std::errc() || end != port.data() + port.size() || value == 0 || value > 65535) {
      return InvalidArgumentError(bad + ": port '" + std::string(port) + "' is not 1..65535");
    }
    out.port = static_cast<uint16_t>(value);
  }
  return out;
}

struct OpenpiConnection::Impl {
  explicit Impl(ConnectionOptions o) : options(std::move(o)), backoff(options.reconnect_initial) {}

  // Runs the io_context until the operation `start` begins has completed. Its
  // deadline is the stream's expiry: when that passes, tcp_stream closes the
  // socket and the operation ends with beast::error::timeout.
  template <typename Start>
  beast::error_code Run(Start&& start) {
    beast::error_code result = net::error::operation_aborted;
    start([&result](beast::error_code ec, auto&&...) { result = ec; });
    ioc.restart();
    ioc.run();
    return result;
  }

  beast::tcp_stream& tcp() { return beast::get_lowest_layer(*ws); }

  // `deadline` names the limit that applied, e.g. "request_timeout_ms 5000".
  Status Failure(const std::string& step, beast::error_code ec, const std::string& deadline) {
    const std::string what = options.server.url + ": " + step;
    if (ec == beast::error::timeout) {
      return DeadlineExceededError(what + " missed its deadline (" + deadline + ")");
    }
    if (ec == websocket::error::closed) {
      const websocket::close_reason& r = ws->reason();
      return UnavailableError(
          what + ": the server closed the connection (code " + std::to_string(r.code) +
          (r.reason.empty() ? "" : ", " + std::string(r.reason.data(), r.reason.size())) + ")");
    }
    if (ec.category() == beast::error_code(websocket::error::closed).category()) {
      return InternalError(what + ": websocket protocol error: " + ec.message());
    }
    return UnavailableError(what + ": " + ec.message());
  }

  void Drop() {
    if (ws) {
      beast::error_code ignored;
      tcp().socket().close(ignored);
      ws.reset();
    }
    open = false;
  }

  // True if an idle open connection has something to read: the server closed
  // it, or sent a ping or anything else unasked. It is reopened, not used.
  bool Stale() {
    pollfd p{tcp().socket().native_handle(), POLLIN | POLLRDHUP, 0};
    return ::poll(&p, 1, 0) != 0;
  }

  Status OpenNow() {
    const Clock::time_point deadline = Clock::now() + options.connect_timeout;
    const std::string limit = "connect_timeout_ms " + Ms(options.connect_timeout);
    HILUMI_ASSIGN_OR_RETURN(std::vector<tcp::endpoint> endpoints,
                            Resolve(options.server, deadline));
    ws = std::make_unique<websocket::stream<beast::tcp_stream>>(ioc);
    ws->read_message_max(kMaxMessageBytes);
    ws->auto_fragment(false);
    ws->set_option(websocket::stream_base::decorator(
        [key = options.api_key](websocket::request_type& request) {
          request.set(http::field::user_agent, "hilumi-openpi");
          if (!key.empty()) request.set(http::field::authorization, "Api-Key " + key);
        }));
    tcp().expires_at(deadline);
    beast::error_code ec = Run([&](auto handler) { tcp().async_connect(endpoints, handler); });
    if (ec) return Failure("connect", ec, limit);
    websocket::response_type response;
    const bool ipv6 = options.server.host.find(':') != std::string::npos;
    const std::string host = (ipv6 ? "[" + options.server.host + "]" : options.server.host) + ":" +
                             std::to_string(options.server.port);
    ec = Run(
        [&](auto handler) { ws->async_handshake(response, host, options.server.target, handler); });
    if (ec == websocket::error::upgrade_declined) {
      return UnavailableError(
          options.server.url + ": the server declined the websocket upgrade: HTTP " +
          std::to_string(response.result_int()) + " " + std::string(response.reason()) +
          (response.body().empty() ? "" : ": " + Quote(response.body())));
    }
    if (ec) return Failure("websocket handshake", ec, limit);
    buffer.clear();
    ec = Run([&](auto handler) { ws->async_read(buffer, handler); });
    if (ec) return Failure("waiting for the metadata frame", ec, limit);
    const std::string frame = beast::buffers_to_string(buffer.data());
    if (ws->got_text()) {
      return InternalError(options.server.url +
                           " sent a text frame instead of its metadata: " + Quote(frame));
    }
    auto metadata = msgpack_numpy::Unpack(frame);
    if (!metadata.ok() || metadata->get().type != msgpack::type::MAP) {
      return InternalError(options.server.url + ": the metadata frame is not a msgpack map" +
                           (metadata.ok() ? "" : ": " + metadata.status().message()));
    }
    tcp().expires_never();
    open = true;
    ++opens;
    return Status::Ok();
  }

  Status Open() {
    if (open) return Status::Ok();
    const Clock::time_point now = Clock::now();
    if (now < next_attempt) {
      if (next_attempt - now > options.connect_timeout) {
        return UnavailableError(options.server.url + ": not reconnecting for another " +
                                Ms(next_attempt - now) + " ms after: " + last_failure);
      }
      std::this_thread::sleep_until(next_attempt);
    }
    Status s = OpenNow();
    if (s.ok()) {
      backoff = options.reconnect_initial;
      next_attempt = {};
      return s;
    }
    Drop();
    last_failure = s.message();
    next_attempt = Clock::now() + backoff;
    backoff = std::min(backoff * 2, options.reconnect_max);
    return s;
  }

  Result<std::string> Call(std::string_view request) {
    const std::string limit = "request_timeout_ms " + Ms(options.request_timeout);
    if (open && Stale()) Drop();
    HILUMI_RETURN_IF_ERROR(Open());
    tcp().expires_after(options.request_timeout);
    ws->binary(true);
    beast::error_code ec = Run([&](auto handler) {
      ws->async_write(net::buffer(request.data(), request.size()), handler);
    });
    if (ec) {
      Status s = Failure("sending the observation", ec, limit);
      Drop();
      return s;
    }
    buffer.clear();
    ec = Run([&](auto handler) { ws->async_read(buffer, handler); });
    if (ec) {
      Status s = Failure("waiting for the reply", ec, limit);
      Drop();
      return s;
    }
    std::string reply = beast::buffers_to_string(buffer.data());
    buffer.clear();
    if (ws->got_text()) {  // openpi closes the connection after its error message
      Drop();
      return InternalError(options.server.url + " answered with an error: " + Quote(reply));
    }
    tcp().expires_never();
    return reply;
  }

  void Close() {
    if (open) {
      tcp().expires_after(kCloseWait);
      (void)Run([&](auto handler) { ws->async_close(websocket::close_code::normal, handler); });
    }
    Drop();
  }

  ConnectionOptions options;
  net::io_context ioc;
  std::unique_ptr<websocket::stream<beast::tcp_stream>> ws;
  beast::flat_buffer buffer;
  bool open = false;
  std::atomic<uint64_t> opens{0};
  Clock::time_point next_attempt{};  // no open before this, after a failed one
  std::chrono::milliseconds backoff;
  std::string last_failure;
};

OpenpiConnection::OpenpiConnection(ConnectionOptions options)
    : impl_(std::make_unique<Impl>(std::move(options))) {}
OpenpiConnection::~OpenpiConnection() { Close(); }

// Asio and Beast report through error codes; what could still throw (memory,
// thread resources) ends the connection instead of the process.
Status OpenpiConnection::Open() {
  try {
    return impl_->Open();
  } catch (const std::exception& e) {
    impl_->Drop();
    return InternalError(impl_->options.server.url + ": opening: " + e.what());
  }
}
Result<std::string> OpenpiConnection::Call(std::string_view request) {
  try {
    return impl_->Call(request);
  } catch (const std::exception& e) {
    impl_->Drop();
    return InternalError(impl_->options.server.url + ": call: " + e.what());
  }
}
void OpenpiConnection::Close() {
  try {
    impl_->Close();
  } catch (const std::exception&) {
    impl_->open = false;
  }
}
bool OpenpiConnection::is_open() const { return impl_->open; }
uint64_t OpenpiConnection::opens() const { return impl_->opens.load(); }

Result<std::unique_ptr<OpenpiPool>> OpenpiPool::Create(const ConnectionOptions& options,
                                                       uint32_t connections) {
  std::unique_ptr<OpenpiPool> pool(new OpenpiPool());
  pool->opened_.resize(connections);
  for (uint32_t i = 0; i < connections; ++i) {
    pool->connections_.push_back(std::make_unique<OpenpiConnection>(options));
  }
  try {
    for (uint32_t i = 0; i < connections; ++i)
      pool->workers_.emplace_back(&OpenpiPool::Work, pool.get(), i);
  } catch (const std::system_error& e) {
    return UnavailableError(std::string("cannot start a connection thread: ") + e.what());
  }
  std::unique_lock<std::mutex> lock(pool->mutex_);
  pool->done_cv_.wait(lock, [&] {
    return std::all_of(pool->opened_.begin(), pool->opened_.end(),
                       [](const std::optional<Status>& s) { return s.has_value(); });
  });
  for (uint32_t i = 0; i < connections; ++i) {
    if (!pool->opened_[i]->ok()) {
      Status s = *pool->opened_[i];
      lock.unlock();
      return s.WithContext("connection " + std::to_string(i + 1) + " of " +
                           std::to_string(connections));
    }
  }
  return pool;
}

OpenpiPool::~OpenpiPool() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  work_cv_.notify_all();
  for (std::thread& t : workers_) t.join();
}

void OpenpiPool::Work(size_t worker) {
  OpenpiConnection& connection = *connections_[worker];
  Status opened = connection.Open();
  std::unique_lock<std::mutex> lock(mutex_);
  opened_[worker] = std::move(opened);
  done_cv_.notify_all();
  while (true) {
    work_cv_.wait(lock, [&] { return stop_ || next_call_ < calls_.size(); });
    if (stop_) {
      lock.unlock();
      connection.Close();  // each worker its own, so a pool closes in one wait
      return;
    }
    const size_t index = next_call_++;
    const CallSpec call = calls_[index];
    Result<std::string> result = InternalError("not run");
    if (auto failed = failed_groups_.find(call.group); failed != failed_groups_.end()) {
      result = failed->second;
    } else {
      lock.unlock();
      result = connection.Call(*call.request);
      lock.lock();
      if (!result.ok()) failed_groups_.emplace(call.group, result.status());
    }
    results_[index] = std::move(result);
    if (progress_) progress_();
    if (--unfinished_ == 0) done_cv_.notify_all();
  }
}

void OpenpiPool::SetProgressHook(std::function<void()> hook) {
  std::lock_guard<std::mutex> lock(mutex_);
  progress_ = std::move(hook);
}

std::vector<Result<std::string>> OpenpiPool::CallAll(std::span<const CallSpec> calls) {
  std::lock_guard<std::mutex> serial(call_mutex_);
  std::unique_lock<std::mutex> lock(mutex_);
  calls_ = calls;
  next_call_ = 0;
  unfinished_ = calls.size();
  results_.assign(calls.size(), std::nullopt);
  failed_groups_.clear();
  work_cv_.notify_all();
  done_cv_.wait(lock, [&] { return unfinished_ == 0; });
  std::vector<Result<std::string>> out;
  out.reserve(calls.size());
  for (auto& r : results_) out.push_back(std::move(*r));
  calls_ = {};
  next_call_ = 0;
  results_.clear();
  return out;
}

uint64_t OpenpiPool::opens() const {
  uint64_t total = 0;
  for (const auto& c : connections_) total += c->opens();
  return total;
}

}  // namespace hilumi::inference::internal
