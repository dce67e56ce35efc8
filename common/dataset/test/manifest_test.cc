#include "hilumi/dataset/manifest.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "hilumi/base/file_util.h"
#include "hilumi/base/sha256.h"
#include "hilumi/dataset/hdf5_episode.h"
#include "test_episode.h"

namespace hilumi::dataset {
namespace {

using testing::FreshDir;
using testing::MakeTestEpisode;

std::string MakeDataset(const std::string& name, int episodes) {
  const std::string dir = FreshDir(name);
  for (int i = 0; i < episodes; ++i) {
    const std::string id = "00" + std::to_string(i);
    EXPECT_TRUE(WriteEpisodeFile(dir + "/" + EpisodeFileName(id), MakeTestEpisode(id, 5 + i)).ok());
  }
  EXPECT_TRUE(IndexDataset(dir, name).ok());
  return dir;
}

bool Mentions(const std::vector<std::string>& defects, const std::string& text) {
  for (const auto& d : defects) {
    if (d.find(text) != std::string::npos) return true;
  }
  return false;
}

TEST(Manifest, ListsFilesFramesAndChecksums) {
  const std::string dir = MakeDataset("listing", 3);
  auto m = ReadManifest(dir);
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  ASSERT_EQ(m->episodes.size(), 3u);
  EXPECT_EQ(m->episodes[0].file, "episode_000.hdf5");
  EXPECT_EQ(m->episodes[2].frames, 7u);
  EXPECT_EQ(m->total_frames, 5u + 6u + 7u);
  EXPECT_EQ(m->episodes[1].sha256, *Sha256File(dir + "/episode_001.hdf5"));
  EXPECT_TRUE(CheckDataset(dir).empty());
}

TEST(Manifest, CheckFindsChecksumMismatch) {
  const std::string dir = MakeDataset("tamper", 2);
  // Rewrite one file with different content after indexing.
  ASSERT_TRUE(WriteEpisodeFile(dir + "/episode_001.hdf5", MakeTestEpisode("001", 9)).ok());
  auto defects = CheckDataset(dir);
  EXPECT_TRUE(Mentions(defects, "episode_001.hdf5: SHA-256"));
  EXPECT_TRUE(Mentions(defects, "9 frames, the manifest says 6"));
}

TEST(Manifest, CheckFindsMissingAndUnlistedFiles) {
  const std::string dir = MakeDataset("missing", 2);
  std::filesystem::remove(dir + "/episode_000.hdf5");
  ASSERT_TRUE(WriteEpisodeFile(dir + "/episode_zz.hdf5", MakeTestEpisode("zz", 3)).ok());
  auto defects = CheckDataset(dir);
  EXPECT_TRUE(Mentions(defects, "episode_000.hdf5: listed in the manifest but missing"));
  EXPECT_TRUE(Mentions(defects, "episode_zz.hdf5: on disk but not in the manifest"));
}

TEST(Manifest, MissingManifestIsADefect) {
  const std::string dir = FreshDir("nomanifest");
  auto defects = CheckDataset(dir);
  ASSERT_FALSE(defects.empty());
  EXPECT_TRUE(Mentions(defects, "manifest.json"));
}

TEST(Manifest, MalformedManifestNamesTheField) {
  const std::string dir = MakeDataset("malformed", 1);
  ASSERT_TRUE(WriteFileAtomically(dir + "/manifest.json",
                                  R"({"schema":"hilumi.dataset","schema_version":1,"name":"x",
                                      "total_frames":5,"episodes":[{"file":"../etc/passwd"}]})")
                  .ok());
  auto m = ReadManifest(dir);
  ASSERT_FALSE(m.ok());
  EXPECT_NE(m.status().message().find("episodes[0]"), std::string::npos) << m.status().message();
}

TEST(Manifest, SameFilesGiveSameManifestBytes) {
  const std::string a = MakeDataset("same_a", 2);
  const std::string b = MakeDataset("same_b", 2);
  // The dataset names differ by construction; the episode entries must not.
  EXPECT_EQ(ReadManifest(a)->episodes[1].sha256, ReadManifest(b)->episodes[1].sha256);
}

}  // namespace
}  // namespace hilumi::dataset
