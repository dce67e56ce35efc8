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

// A dataset of `episodes` files in a fresh directory `name`, indexed under `dataset_name`
// (default: `name`).
std::string MakeDataset(const std::string& name, int episodes, std::string dataset_name = "") {
  const std::string dir = FreshDir(name);
  for (int i = 0; i < episodes; ++i) {
    const std::string id = "00" + std::to_string(i);
    EXPECT_TRUE(WriteEpisodeFile(dir + "/" + EpisodeFileName(id), MakeTestEpisode(id, 5 + i)).ok());
  }
  EXPECT_TRUE(IndexDataset(dir, dataset_name.empty() ? name : dataset_name).ok());
  return dir;
}

std::string ReadText(const std::string& path) { return *ReadFileBytes(path, 1 << 20); }

void WriteText(const std::string& path, const std::string& text) {
  ASSERT_TRUE(WriteFileAtomically(path, text).ok());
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
  EXPECT_TRUE(CheckDataset(dir).defects.empty());
}

TEST(Manifest, CheckFindsChecksumMismatch) {
  const std::string dir = MakeDataset("tamper", 2);
  // Rewrite one file with different content after indexing.
  ASSERT_TRUE(WriteEpisodeFile(dir + "/episode_001.hdf5", MakeTestEpisode("001", 9)).ok());
  auto defects = CheckDataset(dir).defects;
  EXPECT_TRUE(Mentions(defects, "episode_001.hdf5: SHA-256"));
  EXPECT_TRUE(Mentions(defects, "9 frames, the manifest says 6"));
}

TEST(Manifest, CheckFindsMissingAndUnlistedFiles) {
  const std::string dir = MakeDataset("missing", 2);
  std::filesystem::remove(dir + "/episode_000.hdf5");
  ASSERT_TRUE(WriteEpisodeFile(dir + "/episode_zz.hdf5", MakeTestEpisode("zz", 3)).ok());
  auto defects = CheckDataset(dir).defects;
  EXPECT_TRUE(Mentions(defects, "episode_000.hdf5: listed in the manifest but missing"));
  EXPECT_TRUE(Mentions(defects, "episode_zz.hdf5: on disk but not in the manifest"));
}

TEST(Manifest, MissingManifestIsADefect) {
  const std::string dir = FreshDir("nomanifest");
  auto defects = CheckDataset(dir).defects;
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
  // Two directories with the same episodes, indexed under the same dataset name.
  const std::string a = MakeDataset("same_a", 3, "same");
  const std::string b = MakeDataset("same_b", 3, "same");
  EXPECT_EQ(ReadText(a + "/manifest.json"), ReadText(b + "/manifest.json"));
}

// The old check stopped at the first manifest-level problem (a wrong total_frames) and hid
// the missing file, the changed file and the stray file behind it.
TEST(Manifest, CheckListsEveryDefectInOneRunEvenWithAWrongTotal) {
  const std::string dir = MakeDataset("everything", 3);
  std::string text = ReadText(dir + "/manifest.json");
  const std::string total = "\"total_frames\": 18";
  ASSERT_NE(text.find(total), std::string::npos) << text;
  text.replace(text.find(total), total.size(), "\"total_frames\": 19");
  WriteText(dir + "/manifest.json", text);
  std::filesystem::remove(dir + "/episode_000.hdf5");
  ASSERT_TRUE(WriteEpisodeFile(dir + "/episode_001.hdf5", MakeTestEpisode("001", 9)).ok());
  WriteText(dir + "/notes.txt", "hello");

  const auto defects = CheckDataset(dir).defects;

  EXPECT_TRUE(Mentions(defects, "total_frames 19 but the episodes add up to 18"));
  EXPECT_TRUE(Mentions(defects, "episode_000.hdf5: listed in the manifest but missing"));
  EXPECT_TRUE(Mentions(defects, "episode_001.hdf5: SHA-256"));
  EXPECT_TRUE(Mentions(defects, "episode_001.hdf5: 9 frames, the manifest says 6"));
  EXPECT_TRUE(Mentions(defects, "notes.txt: does not belong in a dataset"));
  EXPECT_EQ(defects.size(), 5u);
}

TEST(Manifest, CheckNamesEveryKindOfStrayEntry) {
  const std::string dir = MakeDataset("stray", 1);
  WriteText(dir + "/episode_000.hdf5.partial", "x");
  WriteText(dir + "/episode_bad name.hdf5", "x");
  std::filesystem::create_directories(dir + "/sub");

  const auto defects = CheckDataset(dir).defects;

  EXPECT_TRUE(Mentions(defects, "episode_000.hdf5.partial: left over from an interrupted write"));
  EXPECT_TRUE(Mentions(defects, "episode_bad name.hdf5: not an episode_<id>.hdf5 name"));
  EXPECT_TRUE(Mentions(defects, "sub: a directory"));
  EXPECT_EQ(defects.size(), 3u);
}

TEST(Manifest, CheckReportsCountsOfASoundDataset) {
  const std::string dir = MakeDataset("counts", 2);
  const DatasetReport report = CheckDataset(dir);
  EXPECT_TRUE(report.defects.empty());
  EXPECT_EQ(report.episodes, 2u);
  EXPECT_EQ(report.frames, 11u);
}

TEST(Manifest, EveryMalformedEntryIsListedAndTheRestChecked) {
  const std::string dir = MakeDataset("badentries", 2);
  auto m = ReadManifest(dir);
  ASSERT_TRUE(m.ok());
  std::string text = ReadText(dir + "/manifest.json");
  // Entry 0 gets a negative frame count, and a third entry has no sha256.
  const std::string five = "\"frames\": 5";
  text.replace(text.find(five), five.size(), "\"frames\": -5");
  text.replace(text.rfind("]"), 1,
               R"(, {"file": "episode_zz.hdf5", "episode_id": "zz", "frames": 1, "stream":
               "base", "round": 0, "site": "s", "station": "t", "truncated": false}])");
  WriteText(dir + "/manifest.json", text);

  const ManifestParse parsed = ParseManifest(text, "m.json");

  ASSERT_TRUE(parsed.manifest.has_value());
  EXPECT_EQ(parsed.manifest->episodes.size(), 1u);  // only the sound entry
  EXPECT_TRUE(
      Mentions(parsed.defects, "m.json: episodes[0].frames: is -5, expected a frame count"));
  EXPECT_TRUE(Mentions(parsed.defects, "m.json: episodes[2].sha256: missing"));
  EXPECT_EQ(parsed.defects.size(), 2u);
  EXPECT_EQ(parsed.malformed_files,
            (std::vector<std::string>{"episode_000.hdf5", "episode_zz.hdf5"}));
  // The file of the malformed entry is reported once, as that entry; it is
  // not also called unlisted.
  const auto defects = CheckDataset(dir).defects;
  EXPECT_TRUE(Mentions(defects, "episodes[0].frames: is -5"));
  EXPECT_FALSE(Mentions(defects, "episode_000.hdf5: on disk but not in the manifest"));
  EXPECT_FALSE(ReadManifest(dir).ok());
}

TEST(Manifest, DuplicateKeysAreRefused) {
  const std::string dir = MakeDataset("dupkey", 1);
  std::string text = ReadText(dir + "/manifest.json");
  text.replace(text.find("\"name\""), 6, "\"name\": \"other\", \"name\"");
  WriteText(dir + "/manifest.json", text);
  auto m = ReadManifest(dir);
  ASSERT_FALSE(m.ok());
  EXPECT_NE(m.status().message().find("duplicate key \"name\""), std::string::npos)
      << m.status().message();
}

TEST(Manifest, NotAManifestAtAllIsOneDefect) {
  for (const char* text : {"[]", "{\"schema\": \"x\"}", "{", "{\"schema\": \"hilumi.dataset\"}"}) {
    const ManifestParse parsed = ParseManifest(text, "m.json");
    EXPECT_FALSE(parsed.manifest.has_value()) << text;
    EXPECT_EQ(parsed.defects.size(), 1u) << text;
  }
}

TEST(Manifest, EpisodeFileNamesFollowTheIdRule) {
  EXPECT_TRUE(IsEpisodeFileName("episode_000001.hdf5"));
  EXPECT_TRUE(IsEpisodeFileName("episode_r1-policy-000001.hdf5"));
  EXPECT_FALSE(IsEpisodeFileName("episode_.hdf5"));
  EXPECT_FALSE(IsEpisodeFileName("episode_a b.hdf5"));
  EXPECT_FALSE(IsEpisodeFileName("episode_x.hdf5.partial"));
  EXPECT_FALSE(IsEpisodeFileName("notes.txt"));
}

}  // namespace
}  // namespace hilumi::dataset
