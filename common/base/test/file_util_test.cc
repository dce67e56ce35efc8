#include "hilumi/base/file_util.h"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "hilumi/testing/temp_dir.h"

namespace hilumi {
namespace {

namespace fs = std::filesystem;

std::string FreshDir(const std::string& name) {
  return hilumi::testing::FreshTempDir("file_util_test_" + name);
}

std::string ReadPlain(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

TEST(ReadFileBytes, ReadsAWholeFile) {
  const std::string path = FreshDir("read") + "/f";
  ASSERT_TRUE(WriteFileAtomically(path, std::string("a\0b", 3)).ok());
  auto bytes = ReadFileBytes(path, 100);
  ASSERT_TRUE(bytes.ok()) << bytes.status().ToString();
  EXPECT_EQ(*bytes, std::string("a\0b", 3));
}

TEST(ReadFileBytes, MissingFileIsNotFound) {
  auto r = ReadFileBytes("/nonexistent/hilumi_missing", 100);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kNotFound);
  EXPECT_NE(r.status().message().find("/nonexistent/hilumi_missing"), std::string::npos);
}

TEST(ReadFileBytes, DirectoryIsRefusedAsADirectory) {
  const std::string dir = FreshDir("dir");
  auto r = ReadFileBytes(dir, 100);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("is a directory"), std::string::npos) << r.status().message();
}

TEST(ReadFileBytes, FileLongerThanTheLimitIsRefused) {
  const std::string path = FreshDir("long") + "/f";
  ASSERT_TRUE(WriteFileAtomically(path, std::string(101, 'x')).ok());
  auto r = ReadFileBytes(path, 100);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("more than the 100 bytes"), std::string::npos)
      << r.status().message();
  EXPECT_TRUE(ReadFileBytes(path, 101).ok());
}

TEST(ReadFileBytes, EndlessDeviceStopsAtTheLimit) {
  auto r = ReadFileBytes("/dev/zero", 1 << 20);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("longer than the 1 MiB"), std::string::npos)
      << r.status().message();
}

// A file the process may not read is FAILED_PRECONDITION, not NOT_FOUND. As root (which
// ignores file modes) the read runs in a child process that first drops to user "nobody".
TEST(ReadFileBytes, PermissionDeniedIsNotReportedAsNotFound) {
  const std::string dir = FreshDir("perm");
  const std::string path = dir + "/secret";
  ASSERT_TRUE(WriteFileAtomically(path, "x").ok());
  ASSERT_EQ(::chmod(path.c_str(), 0), 0);
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    if (::geteuid() == 0 && ::setuid(65534) != 0) ::_exit(100);
    auto r = ReadFileBytes(path, 100);
    if (r.ok()) ::_exit(101);
    ::_exit(static_cast<int>(r.status().code()));
  }
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  ASSERT_NE(WEXITSTATUS(status), 100) << "could not drop privileges";
  EXPECT_EQ(WEXITSTATUS(status), static_cast<int>(StatusCode::kFailedPrecondition));
}

TEST(ReadTokenFile, DropsTrailingLineEndsAndRefusesShortOnes) {
  const std::string dir = FreshDir("token");
  std::ofstream(dir + "/ok") << "s3cret-token \r\n\n";
  auto ok = ReadTokenFile(dir + "/ok");
  ASSERT_TRUE(ok.ok()) << ok.status().ToString();
  EXPECT_EQ(*ok, "s3cret-token");
  std::ofstream(dir + "/short") << "1234567\n";  // 7 characters once the newline is gone
  auto short_token = ReadTokenFile(dir + "/short");
  ASSERT_FALSE(short_token.ok());
  EXPECT_EQ(short_token.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(short_token.status().message().find(dir + "/short"), std::string::npos);
  std::ofstream(dir + "/eight") << "12345678";
  EXPECT_TRUE(ReadTokenFile(dir + "/eight").ok());
  std::ofstream(dir + "/big") << std::string(5000, 'x');
  EXPECT_FALSE(ReadTokenFile(dir + "/big").ok());
  EXPECT_EQ(ReadTokenFile(dir + "/missing").status().code(), StatusCode::kNotFound);
}

TEST(ErrnoStatus, MapsErrnoToTheDocumentedCodes) {
  EXPECT_EQ(ErrnoStatus(ENOENT, "p").code(), StatusCode::kNotFound);
  EXPECT_EQ(ErrnoStatus(ENOTDIR, "p").code(), StatusCode::kNotFound);
  EXPECT_EQ(ErrnoStatus(EACCES, "p").code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(ErrnoStatus(EPERM, "p").code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(ErrnoStatus(EISDIR, "p").code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(ErrnoStatus(EIO, "p").code(), StatusCode::kDataLoss);
  EXPECT_EQ(ErrnoStatus(ENOSPC, "p").code(), StatusCode::kResourceExhausted);  // disk full
  EXPECT_EQ(ErrnoStatus(EAGAIN, "p").code(), StatusCode::kUnavailable);
  EXPECT_EQ(ErrnoStatus(EACCES, "f: cannot open").message(), "f: cannot open: Permission denied");
}

TEST(WriteFileAtomically, ReplacesTheFileAndLeavesNoTemporary) {
  const std::string dir = FreshDir("write");
  const std::string path = dir + "/out.json";
  ASSERT_TRUE(WriteFileAtomically(path, "old").ok());
  ASSERT_TRUE(WriteFileAtomically(path, "new contents").ok());
  EXPECT_EQ(ReadPlain(path), "new contents");
  EXPECT_FALSE(fs::exists(path + ".partial"));
  EXPECT_EQ(std::distance(fs::directory_iterator(dir), fs::directory_iterator()), 1);
}

TEST(WriteFileAtomically, EmptyDataGivesAnEmptyFile) {
  const std::string path = FreshDir("empty") + "/e";
  ASSERT_TRUE(WriteFileAtomically(path, "").ok());
  EXPECT_TRUE(fs::exists(path));
  EXPECT_EQ(fs::file_size(path), 0u);
}

TEST(WriteFileAtomically, MissingDirectoryIsAnErrorNamingTheFile) {
  const std::string path = FreshDir("nodir") + "/no/such/dir/f";
  Status st = WriteFileAtomically(path, "x");
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.code(), StatusCode::kNotFound);
  EXPECT_NE(st.message().find(path + ".partial"), std::string::npos) << st.message();
}

TEST(CommitFile, FailedRenameRemovesTheTemporaryAndKeepsTheOldFile) {
  const std::string dir = FreshDir("commit");
  const std::string temp = dir + "/f.partial";
  ASSERT_TRUE(WriteFileAtomically(dir + "/seed", "t").ok());
  fs::rename(dir + "/seed", temp);
  // The target's directory does not exist, so rename() fails.
  Status st = CommitFile(temp, dir + "/missing/f");
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.message().find("rename"), std::string::npos) << st.message();
  EXPECT_FALSE(fs::exists(temp));
}

TEST(CommitFile, MovesTheFinishedFileIntoPlace) {
  const std::string dir = FreshDir("commit_ok");
  { std::ofstream(dir + "/x.partial") << "payload"; }
  ASSERT_TRUE(CommitFile(dir + "/x.partial", dir + "/x").ok());
  EXPECT_EQ(ReadPlain(dir + "/x"), "payload");
  EXPECT_FALSE(fs::exists(dir + "/x.partial"));
}

// Another process's view is checked with util-linux's flock(1): exit 1 means "locked".
int FlockToolStatus(const std::string& path) {
  const int rc = std::system(("flock -n -E 7 " + path + " true").c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

TEST(FileLock, IsExclusiveAcrossProcessesAndNamesItsHolder) {
  const std::string path = FreshDir("lock") + "/ledger.db.lock";
  {
    auto lock = FileLock::Acquire(path);
    ASSERT_TRUE(lock.ok()) << lock.status().ToString();
    EXPECT_EQ(ReadPlain(path), std::to_string(::getpid()) + "\n");
    EXPECT_EQ(FlockToolStatus(path), 7);   // another process cannot take it
    auto again = FileLock::Acquire(path);  // nor can this one, a second time
    ASSERT_FALSE(again.ok());
    EXPECT_EQ(again.status().code(), StatusCode::kFailedPrecondition);
    EXPECT_NE(again.status().message().find("locked by process " + std::to_string(::getpid())),
              std::string::npos)
        << again.status().message();
  }
  EXPECT_EQ(FlockToolStatus(path), 0);  // released with the object
  EXPECT_TRUE(FileLock::Acquire(path).ok());
}

TEST(FileLock, AnUnwritableDirectoryIsAnErrorNamingThePath) {
  auto lock = FileLock::Acquire("/nonexistent-dir/x.lock");
  ASSERT_FALSE(lock.ok());
  EXPECT_NE(lock.status().message().find("/nonexistent-dir/x.lock"), std::string::npos);
}

}  // namespace
}  // namespace hilumi
