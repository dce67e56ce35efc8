// The external trainer's command templates and their runs.
#include "hilumi/trainer_bridge/command.h"

#include <gtest/gtest.h>

#include <chrono>
#include <fstream>
#include <sstream>

#include "hilumi/base/file_util.h"
#include "hilumi/testing/temp_dir.h"

namespace hilumi::trainer_bridge {
namespace {

std::string Read(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

TEST(CommandTemplate, ValuesReachTheCommandExactlyHoweverTheyAreQuoted) {
  const std::string dir = testing::FreshTempDir("cmd-quote");
  const std::string tricky = "it's a \"path\" with $HOME `x` ; rm -rf / and\nnewline";
  auto cmd = ExpandTemplate("printf %s {v} > {out}", {{"v", tricky}, {"out", dir + "/o"}});
  ASSERT_TRUE(cmd.ok()) << cmd.status().ToString();
  ASSERT_TRUE(RunCommand(*cmd, dir + "/log", 30).ok());
  EXPECT_EQ(Read(dir + "/o"), tricky);
}

TEST(CommandTemplate, UnknownPlaceholdersAndOpenBracesAreRefusedAndDoubleBracesAreLiteral) {
  auto unknown = ExpandTemplate("train --data {dat}", {{"data", "x"}});
  ASSERT_FALSE(unknown.ok());
  EXPECT_NE(unknown.status().message().find("{dat}"), std::string::npos);
  EXPECT_NE(unknown.status().message().find("data"), std::string::npos);  // lists the known ones
  EXPECT_FALSE(ExpandTemplate("train {data", {{"data", "x"}}).ok());
  auto literal = ExpandTemplate("awk '{{print}}' {f}", {{"f", "a b"}});
  ASSERT_TRUE(literal.ok());
  EXPECT_EQ(*literal, "awk '{print}' 'a b'");
}

TEST(RunCommand, AFailingCommandIsAnErrorWithItsLogTail) {
  const std::string dir = testing::FreshTempDir("cmd-fail");
  auto r = RunCommand("echo first line; echo 'CUDA out of memory' >&2; exit 3", dir + "/log", 30);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("exited with status 3"), std::string::npos);
  EXPECT_NE(r.status().message().find("CUDA out of memory"), std::string::npos);
  const std::string log = Read(dir + "/log");
  EXPECT_NE(log.find("first line"), std::string::npos);
  EXPECT_NE(log.find("# exit 3"), std::string::npos);
}

TEST(RunCommand, TheTimeLimitStopsTheCommandAndWhatItStarted) {
  const std::string dir = testing::FreshTempDir("cmd-timeout");
  const auto t0 = std::chrono::steady_clock::now();
  // The child sleep would outlive a kill of the shell alone; the group kill stops it too.
  auto r = RunCommand("sleep 60 & echo $! > " + dir + "/child; wait", dir + "/log", 1);
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kDeadlineExceeded);
  EXPECT_LT(took, 30.0);
  const std::string child = Read(dir + "/child");
  ASSERT_FALSE(child.empty());
  // The child is gone (or a zombie being reaped): kill(pid, 0) fails or /proc says Z.
  const std::string stat = Read("/proc/" + std::to_string(std::stoi(child)) + "/stat");
  EXPECT_TRUE(stat.empty() || stat.find(") Z ") != std::string::npos) << stat;
}

// A child that ignores SIGTERM gets SIGKILL 10 s later, also when the shell itself ended at
// the SIGTERM; and a command that exits leaves nothing running in its group.
TEST(RunCommand, AChildIgnoringSigtermIsKilledAndNothingOutlivesTheCommand) {
  const std::string dir = testing::FreshTempDir("cmd-stubborn");
  auto r = RunCommand("(trap '' TERM; exec sleep 60) & echo $! > " + dir + "/child; wait",
                      dir + "/log", 1);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kDeadlineExceeded);
  auto gone = [](const std::string& pid_file) {
    const std::string pid = Read(pid_file);
    if (pid.empty()) return false;
    const std::string stat = Read("/proc/" + std::to_string(std::stoi(pid)) + "/stat");
    return stat.empty() || stat.find(") Z ") != std::string::npos;
  };
  EXPECT_TRUE(gone(dir + "/child"));
  auto ok = RunCommand("sleep 60 & echo $! > " + dir + "/bg; exit 0", dir + "/log2", 30);
  ASSERT_TRUE(ok.ok()) << ok.status().ToString();
  EXPECT_TRUE(gone(dir + "/bg"));
  EXPECT_NE(Read(dir + "/log2").find("stopping what it left running"), std::string::npos);
}

}  // namespace
}  // namespace hilumi::trainer_bridge
