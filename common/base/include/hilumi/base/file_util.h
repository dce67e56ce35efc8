// File helpers: bounded whole-file reads and crash-safe writes.
//
// Reads are always bounded: ReadFileBytes() takes the most bytes the caller
// accepts and refuses anything larger (it never grows memory without limit,
// even on /dev/zero or a pipe that never ends). Each caller documents its limit.
//
// WriteFileAtomically() and CommitFile() leave either the old file or the
// complete new one at `path`, never a torn mix: data is written to the
// sibling `path + ".partial"`, fsync-ed, renamed over `path`, and the
// directory is fsync-ed.
//
// Errors name the path. errno values map to codes as follows: ENOENT and
// ENOTDIR -> NOT_FOUND; EACCES, EPERM and EROFS -> FAILED_PRECONDITION
// ("permission denied" and the like: the file is there, the process may not
// use it); EISDIR, ELOOP, ENAMETOOLONG -> INVALID_ARGUMENT; EIO -> DATA_LOSS;
// anything else -> UNAVAILABLE.
// Threading: free functions, no shared state. Two processes writing the same
// `path` at once share its ".partial" name; callers must not do that.
#ifndef HILUMI_BASE_FILE_UTIL_H_
#define HILUMI_BASE_FILE_UTIL_H_

#include <cstddef>
#include <string>
#include <string_view>

#include "hilumi/base/status.h"

namespace hilumi {

// The Status for a failed system call on a file: `context` + ": " + strerror, code as above.
Status ErrnoStatus(int err, const std::string& context);

// Reads the whole of `path` (a regular file, pipe or character device; "-" is not special),
// at most `max_bytes`. A directory is INVALID_ARGUMENT, so is a file longer than max_bytes.
Result<std::string> ReadFileBytes(const std::string& path, size_t max_bytes);

// A shared secret kept in a file (the coordinator's admin token): the file's text without
// its trailing newlines, carriage returns and spaces. A file of more than 4096 bytes, or
// with fewer than 8 characters left, is refused (INVALID_ARGUMENT naming the file).
Result<std::string> ReadTokenFile(const std::string& path);

// Reads standard input to its end, at most `max_bytes`; `name` labels errors.
Result<std::string> ReadStdinBytes(size_t max_bytes, const std::string& name = "standard input");

// Writes `data` to `path` atomically and durably.
Status WriteFileAtomically(const std::string& path, std::string_view data);

// fsyncs the finished file `temp_path`, renames it to `path`, fsyncs the directory.
// On failure `temp_path` is removed.
Status CommitFile(const std::string& temp_path, const std::string& path);

// An exclusive flock(2) on `path` (created if missing), held for as long as the object lives,
// with the holder's process id written in the file. Another holder, in this process or any
// other, makes Acquire() fail with FAILED_PRECONDITION naming that process id. The kernel
// drops the lock when the holder exits, however it ends, so no stale lock survives a crash.
class FileLock {
 public:
  static Result<FileLock> Acquire(const std::string& path);
  FileLock(FileLock&& other) noexcept : fd_(other.fd_) { other.fd_ = -1; }
  FileLock& operator=(FileLock&& other) noexcept;
  FileLock(const FileLock&) = delete;
  FileLock& operator=(const FileLock&) = delete;
  ~FileLock();

 private:
  explicit FileLock(int fd) : fd_(fd) {}
  int fd_ = -1;
};

}  // namespace hilumi

#endif  // HILUMI_BASE_FILE_UTIL_H_
