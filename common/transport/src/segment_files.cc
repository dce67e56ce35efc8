#include "segment_files.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <memory>
#include <vector>

#include "hilumi/base/file_util.h"
#include "hilumi/base/sha256.h"
#include "hilumi/transport/segment_transfer.h"

namespace hilumi::transport {
namespace {

Status Errno(const std::string& what, const std::string& path) {
  return ErrnoStatus(errno, what + " '" + path + "'");
}

}  // namespace

Status ValidateSegmentId(std::string_view id) {
  if (id.empty() || id.size() > 200) {
    return InvalidArgumentError("segment id '" + std::string(id) + "' has " +
                                std::to_string(id.size()) + " characters, expected 1..200");
  }
  if (id.front() == '/' || id.find("..") != std::string_view::npos) {
    return InvalidArgumentError("segment id '" + std::string(id) +
                                "' starts with '/' or contains '..'");
  }
  for (char c : id) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '.' || c == '_' || c == '/' || c == '-';
    if (!ok) {
      return InvalidArgumentError("segment id '" + std::string(id) + "' contains '" +
                                  std::string(1, c) +
                                  "', expected only letters, digits and . _ / -");
    }
  }
  return Status::Ok();
}

Result<OpenFile> OpenForReading(const std::string& path) {
  OpenFile f;
  f.fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (f.fd < 0) return Errno("cannot open segment file", path);
  struct stat st;
  if (::fstat(f.fd, &st) != 0) {
    Status s = Errno("cannot stat segment file", path);
    ::close(f.fd);
    return s;
  }
  if (!S_ISREG(st.st_mode)) {
    ::close(f.fd);
    return InvalidArgumentError("segment file '" + path + "' is not a regular file");
  }
  f.size = static_cast<uint64_t>(st.st_size);
  return f;
}

Result<std::string> Sha256OfFd(int fd, uint64_t size) {
  Sha256 hasher;
  std::vector<uint8_t> buffer(1 << 20);
  uint64_t offset = 0;
  while (offset < size) {
    const size_t want = static_cast<size_t>(std::min<uint64_t>(buffer.size(), size - offset));
    HILUMI_RETURN_IF_ERROR(ReadAt(fd, buffer.data(), want, offset, "(segment)"));
    hasher.Update(buffer.data(), want);
    offset += want;
  }
  return hasher.HexDigest();
}

Status ReadAt(int fd, uint8_t* data, size_t size, uint64_t offset, const std::string& path) {
  size_t done = 0;
  while (done < size) {
    const ssize_t n = ::pread(fd, data + done, size - done, static_cast<off_t>(offset + done));
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) return Errno("cannot read", path);
    if (n == 0) {
      return DataLossError("'" + path + "' ended at " + std::to_string(offset + done) +
                           " bytes, expected " + std::to_string(offset + size) +
                           " (changed while being sent?)");
    }
    done += static_cast<size_t>(n);
  }
  return Status::Ok();
}

Status WriteAt(int fd, const uint8_t* data, size_t size, uint64_t offset, const std::string& path) {
  size_t done = 0;
  while (done < size) {
    const ssize_t n = ::pwrite(fd, data + done, size - done, static_cast<off_t>(offset + done));
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) return Errno("cannot write", path);
    done += static_cast<size_t>(n);
  }
  return Status::Ok();
}

Status SyncData(int fd, const std::string& path) {
  if (::fdatasync(fd) != 0) return Errno("cannot sync", path);
  return Status::Ok();
}

Status SyncDirectory(const std::string& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return Errno("cannot open directory", dir);
  const int rc = ::fsync(fd);
  ::close(fd);
  if (rc != 0) return Errno("cannot sync directory", dir);
  return Status::Ok();
}

std::string SegmentFileName(const std::string& segment_id) {
  std::string name;
  for (char c : segment_id) {
    if (c == '/') {
      name += "%2F";
    } else {
      name += c;
    }
  }
  return name;
}

}  // namespace hilumi::transport
