#include "hilumi/base/file_util.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace hilumi {
namespace {

std::string Errno() { return std::strerror(errno); }

Status SyncPath(const std::string& path, int flags) {
  const int fd = ::open(path.c_str(), flags);
  if (fd < 0) return UnavailableError(path + ": cannot open for fsync: " + Errno());
  const int rc = ::fsync(fd);
  const std::string err = Errno();
  ::close(fd);
  if (rc != 0) return UnavailableError(path + ": fsync failed: " + err);
  return Status::Ok();
}

}  // namespace

Result<std::string> ReadFileBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFoundError(path + ": cannot open (" + Errno() + ")");
  std::ostringstream buf;
  buf << in.rdbuf();
  if (in.bad()) return DataLossError(path + ": read error");
  return buf.str();
}

Status CommitFile(const std::string& temp_path, const std::string& path) {
  HILUMI_RETURN_IF_ERROR(SyncPath(temp_path, O_RDONLY));
  if (std::rename(temp_path.c_str(), path.c_str()) != 0) {
    const std::string err = Errno();
    std::remove(temp_path.c_str());
    return UnavailableError(path + ": rename from " + temp_path + " failed: " + err);
  }
  std::string dir = std::filesystem::path(path).parent_path().string();
  if (dir.empty()) dir = ".";
  return SyncPath(dir, O_RDONLY | O_DIRECTORY);
}

Status WriteFileAtomically(const std::string& path, std::string_view data) {
  const std::string temp = path + ".partial";
  {
    std::ofstream out(temp, std::ios::binary | std::ios::trunc);
    if (!out) return UnavailableError(temp + ": cannot create (" + Errno() + ")");
    out.write(data.data(), static_cast<std::streamsize>(data.size()));
    out.flush();
    if (!out) {
      std::remove(temp.c_str());
      return UnavailableError(temp + ": write failed (disk full?)");
    }
  }
  return CommitFile(temp, path);
}

}  // namespace hilumi
