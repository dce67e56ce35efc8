#include "hilumi/dataset/hdf5_episode.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "hilumi/base/file_util.h"
#include "hilumi/base/sha256.h"
#include "hilumi/dataset/manifest.h"
#include "test_episode.h"

namespace hilumi::dataset {
namespace {

using testing::FreshDir;
using testing::MakeTestEpisode;

bool HasDefectContaining(const std::vector<std::string>& defects, const std::string& text) {
  for (const auto& d : defects) {
    if (d.find(text) != std::string::npos) return true;
  }
  return false;
}

TEST(Hdf5Episode, RoundTripKeepsEveryFieldAndAttribute) {
  const std::string dir = FreshDir("roundtrip");
  Episode e = MakeTestEpisode("000007", 12);
  e.meta.stream = EpisodeStream::kPolicy;
  e.meta.round = 3;
  e.meta.trigger = {"policy_ood", 1.7, 1.2, 4411};
  e.meta.truncated = true;
  const std::string path = dir + "/" + EpisodeFileName("000007");

  ASSERT_TRUE(WriteEpisodeFile(path, e).ok());
  auto back = ReadEpisodeFile(path);

  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(back->meta.episode_id, "000007");
  EXPECT_EQ(back->meta.task, e.meta.task);
  EXPECT_EQ(back->meta.site, "site-a");
  EXPECT_EQ(back->meta.station, "st-1");
  EXPECT_EQ(back->meta.operator_id, "op-7");
  EXPECT_EQ(back->meta.round, 3);
  EXPECT_EQ(back->meta.stream, EpisodeStream::kPolicy);
  EXPECT_EQ(back->meta.trigger.kind, "policy_ood");
  EXPECT_DOUBLE_EQ(back->meta.trigger.score, 1.7);
  EXPECT_DOUBLE_EQ(back->meta.trigger.threshold, 1.2);
  EXPECT_EQ(back->meta.trigger.frame, 4411);
  EXPECT_TRUE(back->meta.truncated);
  EXPECT_TRUE(back->meta.simulated);
  EXPECT_EQ(back->qpos, e.qpos);
  EXPECT_EQ(back->action, e.action);
  EXPECT_EQ(back->timestamp, e.timestamp);
  EXPECT_EQ(back->frame_id, e.frame_id);
  EXPECT_EQ(back->wrist, e.wrist);
  EXPECT_EQ(back->third, e.third);
  EXPECT_TRUE(FindEpisodeDefects(path).empty());
}

TEST(Hdf5Episode, SameEpisodeGivesSameBytes) {
  const std::string dir = FreshDir("deterministic");
  const Episode e = MakeTestEpisode("a", 5);
  ASSERT_TRUE(WriteEpisodeFile(dir + "/one.hdf5", e).ok());
  ASSERT_TRUE(WriteEpisodeFile(dir + "/two.hdf5", e).ok());
  EXPECT_EQ(*Sha256File(dir + "/one.hdf5"), *Sha256File(dir + "/two.hdf5"));
}

TEST(Hdf5Episode, InvalidEpisodeWritesNothing) {
  const std::string dir = FreshDir("invalid");
  Episode e = MakeTestEpisode("b", 4);
  e.qpos[2][3] = 0.5f;  // quaternion norm off unit
  const std::string path = dir + "/episode_b.hdf5";
  Status st = WriteEpisodeFile(path, e);
  EXPECT_FALSE(st.ok());
  EXPECT_NE(st.message().find("qpos[2]"), std::string::npos) << st.message();
  EXPECT_FALSE(std::filesystem::exists(path));
  EXPECT_FALSE(std::filesystem::exists(path + ".partial"));
}

TEST(Hdf5Episode, RejectsNonMonotonicTimeOnWrite) {
  Episode e = MakeTestEpisode("c", 4);
  e.timestamp[3] = e.timestamp[1];
  EXPECT_FALSE(WriteEpisodeFile(FreshDir("time") + "/x.hdf5", e).ok());
}

TEST(Hdf5Episode, NotHdf5IsAClearError) {
  const std::string path = FreshDir("garbage") + "/episode_x.hdf5";
  ASSERT_TRUE(WriteFileAtomically(path, "this is not hdf5").ok());
  auto r = ReadEpisodeFile(path);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(r.status().message().find("not an HDF5 file"), std::string::npos);
}

TEST(Hdf5Episode, TruncatedFileIsReportedNotCrashed) {
  const std::string dir = FreshDir("truncated");
  const std::string path = dir + "/episode_t.hdf5";
  ASSERT_TRUE(WriteEpisodeFile(path, MakeTestEpisode("t", 20)).ok());
  std::filesystem::resize_file(path, std::filesystem::file_size(path) / 2);
  EXPECT_FALSE(ReadEpisodeFile(path).ok());
  EXPECT_FALSE(FindEpisodeDefects(path).empty());
}

TEST(Hdf5Episode, MissingFileIsNamed) {
  auto defects = FindEpisodeDefects("/nonexistent/episode_q.hdf5");
  ASSERT_EQ(defects.size(), 1u);
  EXPECT_NE(defects[0].find("does not exist"), std::string::npos);
}

TEST(Hdf5Episode, CorruptJpegFrameIsListed) {
  const std::string dir = FreshDir("badjpeg");
  Episode e = MakeTestEpisode("j", 6);
  e.third[4] = std::vector<uint8_t>(50, 0x42);  // not an image
  const std::string path = dir + "/episode_j.hdf5";
  ASSERT_TRUE(WriteEpisodeFile(path, e).ok());
  auto defects = FindEpisodeDefects(path);
  EXPECT_TRUE(HasDefectContaining(defects, "/observations/images/third[4]"));
}

TEST(Hdf5Episode, HeaderReadsFrameCountWithoutImages) {
  const std::string path = FreshDir("header") + "/episode_h.hdf5";
  ASSERT_TRUE(WriteEpisodeFile(path, MakeTestEpisode("h", 9)).ok());
  auto h = ReadEpisodeHeader(path);
  ASSERT_TRUE(h.ok()) << h.status().ToString();
  EXPECT_EQ(h->frames, 9u);
  EXPECT_EQ(h->meta.episode_id, "h");
}

TEST(EpisodeId, RejectsPathCharacters) {
  EXPECT_FALSE(ValidateEpisodeId("../x").ok());
  EXPECT_FALSE(ValidateEpisodeId("").ok());
  EXPECT_TRUE(ValidateEpisodeId("r1-site_a.07").ok());
}

}  // namespace
}  // namespace hilumi::dataset
