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

// Reads standard input to its end, at most `max_bytes`; `name` labels errors.
Result<std::string> ReadStdinBytes(size_t max_bytes, const std::string& name = "standard input");

// Writes `data` to `path` atomically and durably.
Status WriteFileAtomically(const std::string& path, std::string_view data);

// fsyncs the finished file `temp_path`, renames it to `path`, fsyncs the directory.
// On failure `temp_path` is removed.
Status CommitFile(const std::string& temp_path, const std::string& path);

}  // namespace hilumi

#endif  // HILUMI_BASE_FILE_UTIL_H_
