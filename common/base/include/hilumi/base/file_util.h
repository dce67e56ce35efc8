// Durable file helpers: whole-file reads and crash-safe writes.
//
// WriteFileAtomically() and CommitFile() leave either the old file or the
// complete new one at `path`, never a torn mix: data is written to a temporary
// sibling, fsync-ed, renamed over `path`, and the directory is fsync-ed.
// Threading: free functions, no shared state.
#ifndef HILUMI_BASE_FILE_UTIL_H_
#define HILUMI_BASE_FILE_UTIL_H_

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "hilumi/base/status.h"

namespace hilumi {

// Reads a whole file; NotFound if it does not exist.
Result<std::string> ReadFileBytes(const std::string& path);

// Writes `data` to `path` atomically and durably.
Status WriteFileAtomically(const std::string& path, std::string_view data);

// fsyncs the finished file `temp_path`, renames it to `path`, fsyncs the directory.
Status CommitFile(const std::string& temp_path, const std::string& path);

}  // namespace hilumi

#endif  // HILUMI_BASE_FILE_UTIL_H_
