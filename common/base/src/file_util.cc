#include "hilumi/base/file_util.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>

namespace hilumi {
namespace {

// Closes a file descriptor on every path out of a function.
class Fd {
 public:
  explicit Fd(int fd) : fd_(fd) {}
  ~Fd() {
    if (fd_ >= 0) ::close(fd_);
  }
  Fd(const Fd&) = delete;
  Fd& operator=(const Fd&) = delete;
  int get() const { return fd_; }
  // Closes now and reports close()'s own error (a deferred write error shows up here).
  int Close() {
    const int rc = ::close(fd_);
    fd_ = -1;
    return rc;
  }
  int Release() {
    const int fd = fd_;
    fd_ = -1;
    return fd;
  }

 private:
  int fd_;
};

std::string Limit(size_t bytes) {
  if (bytes % (1024 * 1024) == 0) return std::to_string(bytes / (1024 * 1024)) + " MiB";
  return std::to_string(bytes) + " bytes";
}

// Reads `fd` to its end into a string, refusing more than max_bytes.
Result<std::string> ReadAll(int fd, const std::string& name, size_t max_bytes) {
  std::string out;
  char buf[1 << 16];
  while (true) {
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n < 0) {
      if (errno == EINTR) continue;
      return ErrnoStatus(errno, name + ": read failed");
    }
    if (n == 0) return out;
    if (out.size() + static_cast<size_t>(n) > max_bytes) {
      return InvalidArgumentError(name + ": longer than the " + Limit(max_bytes) +
                                  " this input may have");
    }
    out.append(buf, static_cast<size_t>(n));
  }
}

Status SyncPath(const std::string& path, int flags) {
  Fd fd(::open(path.c_str(), flags | O_CLOEXEC));
  if (fd.get() < 0) return ErrnoStatus(errno, path + ": cannot open for fsync");
  if (::fsync(fd.get()) != 0) return ErrnoStatus(errno, path + ": fsync failed");
  return Status::Ok();
}

}  // namespace

Status ErrnoStatus(int err, const std::string& context) {
  std::string message = context + ": " + std::strerror(err);
  switch (err) {
    case ENOENT:
    case ENOTDIR:
      return NotFoundError(std::move(message));
    case EACCES:
    case EPERM:
    case EROFS:
      return FailedPreconditionError(std::move(message));
    case EISDIR:
    case ELOOP:
    case ENAMETOOLONG:
      return InvalidArgumentError(std::move(message));
    case EIO:
      return DataLossError(std::move(message));
    case ENOSPC:
    case EDQUOT:
      return ResourceExhaustedError(std::move(message));
    default:
      return UnavailableError(std::move(message));
  }
}

Result<std::string> ReadTokenFile(const std::string& path) {
  HILUMI_ASSIGN_OR_RETURN(std::string text, ReadFileBytes(path, 4096));
  while (!text.empty() && (text.back() == '\n' || text.back() == '\r' || text.back() == ' ')) {
    text.pop_back();
  }
  if (text.size() < 8) {
    return InvalidArgumentError("admin token file " + path + " holds fewer than 8 characters");
  }
  return text;
}

Result<std::string> ReadFileBytes(const std::string& path, size_t max_bytes) {
  Fd fd(::open(path.c_str(), O_RDONLY | O_CLOEXEC));
  if (fd.get() < 0) return ErrnoStatus(errno, path + ": cannot open");
  struct stat st {};
  if (::fstat(fd.get(), &st) != 0) return ErrnoStatus(errno, path + ": cannot stat");
  if (S_ISDIR(st.st_mode)) return InvalidArgumentError(path + ": is a directory, expected a file");
  if (S_ISREG(st.st_mode) && static_cast<uint64_t>(st.st_size) > max_bytes) {
    return InvalidArgumentError(path + ": " + std::to_string(st.st_size) +
                                " bytes, more than the " + Limit(max_bytes) +
                                " this input may have");
  }
  return ReadAll(fd.get(), path, max_bytes);
}

Result<std::string> ReadStdinBytes(size_t max_bytes, const std::string& name) {
  return ReadAll(STDIN_FILENO, name, max_bytes);
}

Status CommitFile(const std::string& temp_path, const std::string& path) {
  Status synced = SyncPath(temp_path, O_RDONLY);
  if (!synced.ok()) {
    std::remove(temp_path.c_str());
    return synced;
  }
  if (std::rename(temp_path.c_str(), path.c_str()) != 0) {
    const int err = errno;
    std::remove(temp_path.c_str());
    return ErrnoStatus(err, path + ": rename from " + temp_path + " failed");
  }
  std::string dir = std::filesystem::path(path).parent_path().string();
  if (dir.empty()) dir = ".";
  return SyncPath(dir, O_RDONLY | O_DIRECTORY);
}

Status WriteFileAtomically(const std::string& path, std::string_view data) {
  const std::string temp = path + ".partial";
  Fd fd(::open(temp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644));
  if (fd.get() < 0) return ErrnoStatus(errno, temp + ": cannot create");
  size_t done = 0;
  while (done < data.size()) {
    const ssize_t n = ::write(fd.get(), data.data() + done, data.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int err = n < 0 ? errno : EIO;
      std::remove(temp.c_str());
      return ErrnoStatus(err, temp + ": write failed");
    }
    done += static_cast<size_t>(n);
  }
  if (::fsync(fd.get()) != 0 || fd.Close() != 0) {
    const int err = errno;
    std::remove(temp.c_str());
    return ErrnoStatus(err, temp + ": cannot flush to disk");
  }
  // CommitFile fsyncs the temp file again (cheap, nothing is dirty) and does the rename.
  return CommitFile(temp, path);
}

Result<FileLock> FileLock::Acquire(const std::string& path) {
  Fd fd(::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644));
  if (fd.get() < 0) return ErrnoStatus(errno, path + ": cannot open the lock file");
  while (::flock(fd.get(), LOCK_EX | LOCK_NB) != 0) {
    if (errno == EINTR) continue;
    if (errno != EWOULDBLOCK) return ErrnoStatus(errno, path + ": cannot lock");
    char buf[32] = {};
    const ssize_t n = ::pread(fd.get(), buf, sizeof buf - 1, 0);
    std::string holder = n > 0 ? std::string(buf, static_cast<size_t>(n)) : "";
    while (!holder.empty() && (holder.back() == '\n' || holder.back() == ' ')) holder.pop_back();
    return FailedPreconditionError(path + " is locked by process " +
                                   (holder.empty() ? std::string("(unknown)") : holder) +
                                   ": another process is using it");
  }
  const std::string pid = std::to_string(::getpid()) + "\n";
  if (::ftruncate(fd.get(), 0) != 0 ||
      ::pwrite(fd.get(), pid.data(), pid.size(), 0) != static_cast<ssize_t>(pid.size())) {
    return ErrnoStatus(errno, path + ": cannot write the lock holder's process id");
  }
  return FileLock(fd.Release());
}

FileLock& FileLock::operator=(FileLock&& other) noexcept {
  if (this != &other) {
    if (fd_ >= 0) ::close(fd_);
    fd_ = other.fd_;
    other.fd_ = -1;
  }
  return *this;
}

FileLock::~FileLock() {
  if (fd_ >= 0) ::close(fd_);
}

}  // namespace hilumi
