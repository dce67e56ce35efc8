// A small tmpfs mounted for a test (root only), so a "disk full" can be made for real.
// Threading: one thread.
#ifndef HILUMI_STATIONS_TEST_TMPFS_H_
#define HILUMI_STATIONS_TEST_TMPFS_H_

#include <sys/mount.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <string>

namespace hilumi::stations::testing {

class Tmpfs {
 public:
  // Mounts a tmpfs of `size` (e.g. "4m") at `dir` (created). ok() says whether it worked;
  // error() why not (not root, no CAP_SYS_ADMIN).
  Tmpfs(std::string dir, const std::string& size) : dir_(std::move(dir)) {
    std::filesystem::create_directories(dir_);
    if (::geteuid() != 0) {
      error_ = "not root";
    } else if (::mount("tmpfs", dir_.c_str(), "tmpfs", 0, ("size=" + size).c_str()) != 0) {
      error_ = std::string("mount tmpfs: ") + std::strerror(errno);
    } else {
      mounted_ = true;
    }
  }
  ~Tmpfs() {
    if (mounted_) ::umount2(dir_.c_str(), MNT_DETACH);
  }
  Tmpfs(const Tmpfs&) = delete;
  Tmpfs& operator=(const Tmpfs&) = delete;

  bool ok() const { return mounted_; }
  const std::string& error() const { return error_; }
  // Gives the file system a new size (the disk "freed"); false if the kernel refused.
  bool Resize(const std::string& size) {
    return ::mount("tmpfs", dir_.c_str(), "tmpfs", MS_REMOUNT, ("size=" + size).c_str()) == 0;
  }

 private:
  std::string dir_;
  bool mounted_ = false;
  std::string error_;
};

}  // namespace hilumi::stations::testing

#endif  // HILUMI_STATIONS_TEST_TMPFS_H_
