// Private: the file operations of segment transfer, with errors that name
// the file and the reason (errno text).
#ifndef HILUMI_TRANSPORT_SRC_SEGMENT_FILES_H_
#define HILUMI_TRANSPORT_SRC_SEGMENT_FILES_H_

#include <cstdint>
#include <string>

#include "hilumi/base/status.h"

namespace hilumi::transport {

struct OpenFile {
  int fd = -1;
  uint64_t size = 0;
};

// A regular file opened read-only.
Result<OpenFile> OpenForReading(const std::string& path);
// Lowercase hex SHA-256 of the first `size` bytes of `fd`.
Result<std::string> Sha256OfFd(int fd, uint64_t size);
Status ReadAt(int fd, uint8_t* data, size_t size, uint64_t offset, const std::string& path);
Status WriteAt(int fd, const uint8_t* data, size_t size, uint64_t offset, const std::string& path);
Status SyncData(int fd, const std::string& path);
// Makes a directory entry (a new or renamed file in `dir`) durable.
Status SyncDirectory(const std::string& dir);
// A segment id as a file name: '/' becomes "%2F" (ids have no '%').
std::string SegmentFileName(const std::string& segment_id);

}  // namespace hilumi::transport

#endif  // HILUMI_TRANSPORT_SRC_SEGMENT_FILES_H_
