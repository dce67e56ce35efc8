// Status and Result<T>: the error currency of hilumi.
//
// Every fallible call that crosses a component or process boundary returns a
// [[nodiscard]] Status (no value) or Result<T> (a value or an error). Errors
// carry a code and a message that names the bad input and what was expected,
// e.g. `samples[3][7][4]: quaternion norm 0.81 is off unit norm by more than 1e-3`.
//
// Invariants: an OK Status has an empty message; a Result holds exactly one of
// a value or a non-OK Status.
// Threading: value types, no shared state; safe to move between threads.
#ifndef HILUMI_BASE_STATUS_H_
#define HILUMI_BASE_STATUS_H_

#include <string>
#include <string_view>
#include <utility>
#include <variant>

namespace hilumi {

enum class StatusCode {
  kOk = 0,
  kInvalidArgument,     // the caller passed bad input (config, flag, sample, file content)
  kNotFound,            // a named thing (file, topic, server, round) does not exist
  kAlreadyExists,       // creating something that is already there
  kFailedPrecondition,  // the system is not in a state where the call makes sense
  kDeadlineExceeded,    // no answer before the deadline
  kUnavailable,         // a peer or resource is (maybe temporarily) unreachable
  kDataLoss,            // corrupt or truncated data (checksums, CDR, HDF5)
  kUnimplemented,       // not built (yet); never returned as a fake success
  kInternal,            // a broken invariant or an error from a third-party library
  kResourceExhausted,   // a bounded queue or budget is full; retry later or elsewhere
};

// Human-readable name of a code, e.g. "INVALID_ARGUMENT".
std::string_view StatusCodeName(StatusCode code);

class [[nodiscard]] Status {
 public:
  Status() = default;
  Status(StatusCode code, std::string message);

  static Status Ok() { return Status(); }

  bool ok() const { return code_ == StatusCode::kOk; }
  StatusCode code() const { return code_; }
  const std::string& message() const { return message_; }

  // "CODE: message", or "OK".
  std::string ToString() const;

  // Returns a copy whose message is "context: message" (no-op on OK).
  Status WithContext(std::string_view context) const;

 private:
  StatusCode code_ = StatusCode::kOk;
  std::string message_;
};

Status InvalidArgumentError(std::string message);
Status NotFoundError(std::string message);
Status AlreadyExistsError(std::string message);
Status FailedPreconditionError(std::string message);
Status DeadlineExceededError(std::string message);
Status UnavailableError(std::string message);
Status DataLossError(std::string message);
Status UnimplementedError(std::string message);
Status InternalError(std::string message);
Status ResourceExhaustedError(std::string message);

// A value of type T or an error Status. Accessing value() of an error Result
// is a programming error: std::get throws std::bad_variant_access, which ends
// the process (no code catches it). A Result built from an OK Status holds no
// value, so it becomes an INTERNAL error that says so.
template <typename T>
class [[nodiscard]] Result {
 public:
  Result(T value) : storage_(std::move(value)) {}  // NOLINT: implicit by design
  Result(Status status)                            // NOLINT: implicit by design
      : storage_(status.ok() ? InternalError("Result<T> built from an OK Status without a value")
                             : std::move(status)) {}

  bool ok() const { return std::holds_alternative<T>(storage_); }
  const Status& status() const {
    static const Status kOkStatus;
    return ok() ? kOkStatus : std::get<Status>(storage_);
  }

  T& value() & { return std::get<T>(storage_); }
  const T& value() const& { return std::get<T>(storage_); }
  T&& value() && { return std::get<T>(std::move(storage_)); }

  T* operator->() { return &value(); }
  const T* operator->() const { return &value(); }
  T& operator*() & { return value(); }
  const T& operator*() const& { return value(); }

 private:
  std::variant<T, Status> storage_;
};

}  // namespace hilumi

// Returns early from the enclosing function if `expr` (a Status) is not OK.
#define HILUMI_RETURN_IF_ERROR(expr)                 \
  do {                                               \
    ::hilumi::Status hilumi_status_ = (expr);        \
    if (!hilumi_status_.ok()) return hilumi_status_; \
  } while (0)

#define HILUMI_CONCAT_INNER_(a, b) a##b
#define HILUMI_CONCAT_(a, b) HILUMI_CONCAT_INNER_(a, b)

// `HILUMI_ASSIGN_OR_RETURN(auto x, MakeX());` unwraps a Result or returns its error.
#define HILUMI_ASSIGN_OR_RETURN(lhs, expr)                    \
  auto HILUMI_CONCAT_(hilumi_result_, __LINE__) = (expr);     \
  if (!HILUMI_CONCAT_(hilumi_result_, __LINE__).ok())         \
    return HILUMI_CONCAT_(hilumi_result_, __LINE__).status(); \
  lhs = std::move(HILUMI_CONCAT_(hilumi_result_, __LINE__)).value()

#endif  // HILUMI_BASE_STATUS_H_
