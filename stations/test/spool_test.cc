#include "hilumi/stations/spool.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>

#include "hilumi/base/sha256.h"
#include "hilumi/dataset/hdf5_episode.h"
#include "tmpfs.h"

namespace hilumi::stations {
namespace {

namespace fs = std::filesystem;

std::string TempDir(const std::string& name) {
  const std::string dir =
      ::testing::TempDir() + "/spool_" + name + "_" + std::to_string(::getpid());
  fs::remove_all(dir);
  return dir;
}

SegmentHeader Header(const std::string& id) {
  SegmentHeader h;
  h.segment_id = "a/st1/" + id + "/0";
  h.episode_id = "a-st1-" + id;
  h.lease_id = "lease-1";
  h.site = "a";
  h.station = "a/st1";
  h.task = "stack";
  h.prompt = "stack the red cube on the blue cube";
  h.round = 1;
  h.stream = dataset::EpisodeStream::kPolicy;
  h.trigger.kind = "policy_ood";
  h.trigger.score = 0.3;
  h.trigger.threshold = 0.1;
  h.trigger.frame = 4;
  return h;
}

SpoolFrame Frame(int t) {
  SpoolFrame f;
  f.frame_id = t;
  f.timestamp = 1.8e9 + t / 30.0;
  f.qpos = {0.01f * t, 0.1f, 0.2f, 1, 0, 0, 0, 0.5f};
  f.action = {0.01f * (t + 1), 0.1f, 0.2f, 1, 0, 0, 0, 0.5f};
  // Not real JPEGs: the spool stores image bytes as given.
  f.wrist.assign(100 + t, static_cast<uint8_t>(t));
  f.third.assign(200 + t, static_cast<uint8_t>(t + 1));
  return f;
}

SpoolOptions Options(const std::string& dir) {
  SpoolOptions o;
  o.dir = dir;
  o.min_free_bytes = 1 << 20;
  return o;
}

TEST(Spool, SealedFileHoldsExactlyTheAppendedFramesAndItsRecordedSha) {
  const std::string dir = TempDir("seal");
  auto spool = Spool::Open(Options(dir));
  ASSERT_TRUE(spool.ok()) << spool.status().ToString();
  auto w = (*spool)->Begin(Header("x"));
  ASSERT_TRUE(w.ok()) << w.status().ToString();
  for (int t = 0; t < 5; ++t) ASSERT_TRUE((*w)->Append(Frame(t)).ok());
  // Real JPEGs are needed only by the episode checks; the writer stores bytes as given.
  auto sealed = (*w)->Seal(false);
  ASSERT_TRUE(sealed.ok()) << sealed.status().ToString();
  EXPECT_EQ(sealed->frames, 5u);
  EXPECT_FALSE(sealed->truncated);
  auto sha = Sha256File(sealed->file);
  ASSERT_TRUE(sha.ok());
  EXPECT_EQ(*sha, sealed->sha256);
  auto e = dataset::ReadEpisodeFile(sealed->file);
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  ASSERT_EQ(e->size(), 5u);
  for (int t = 0; t < 5; ++t) {
    const SpoolFrame f = Frame(t);
    EXPECT_EQ(e->wrist[t], f.wrist);
    EXPECT_EQ(e->third[t], f.third);
    EXPECT_EQ(e->qpos[t], f.qpos);
    EXPECT_EQ(e->action[t], f.action);
    EXPECT_EQ(e->frame_id[t], t);
    EXPECT_DOUBLE_EQ(e->timestamp[t], f.timestamp);
  }
  EXPECT_EQ(e->meta.episode_id, "a-st1-x");
  EXPECT_EQ(e->meta.station, "a/st1");
  EXPECT_EQ(e->meta.trigger.kind, "policy_ood");
  EXPECT_DOUBLE_EQ(e->meta.trigger.score, 0.3);
  // Listed again by a later start (uploads are idempotent).
  spool->reset();
  auto again = Spool::Open(Options(dir));
  ASSERT_TRUE(again.ok());
  auto rec = (*again)->Recover();
  ASSERT_TRUE(rec.ok());
  ASSERT_EQ(rec->ready.size(), 1u);
  EXPECT_EQ(rec->ready[0].sha256, sealed->sha256);
  EXPECT_FALSE(rec->ready[0].recovered);
}

TEST(Spool, ACrashCutLogIsSealedTruncatedAtItsLastWholeFrameAndTheTornTailCut) {
  const std::string dir = TempDir("torn");
  {
    auto spool = Spool::Open(Options(dir));
    ASSERT_TRUE(spool.ok());
    auto w = (*spool)->Begin(Header("y"));
    ASSERT_TRUE(w.ok());
    for (int t = 0; t < 3; ++t) ASSERT_TRUE((*w)->Append(Frame(t)).ok());
    // The writer is dropped without Seal, as a SIGKILL would leave it.
  }
  // Half a fourth record: its prefix and some payload, as a write cut mid-way leaves it.
  {
    std::ofstream log(dir + "/a-st1-y/frames.log", std::ios::binary | std::ios::app);
    const char torn[] = {0x48, 0x53, 0x50, 0x31, 0x10, 0x27, 0, 0, 1, 2, 3, 4, 2, 9, 9, 9};
    log.write(torn, sizeof torn);
  }
  auto spool = Spool::Open(Options(dir));
  ASSERT_TRUE(spool.ok());
  auto rec = (*spool)->Recover();
  ASSERT_TRUE(rec.ok()) << rec.status().ToString();
  ASSERT_EQ(rec->ready.size(), 1u);
  EXPECT_EQ(rec->torn_bytes, 16u);
  const SealedSegment& s = rec->ready[0];
  EXPECT_TRUE(s.recovered);
  EXPECT_TRUE(s.truncated);
  EXPECT_EQ(s.frames, 3u);
  auto e = dataset::ReadEpisodeFile(s.file);
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  EXPECT_TRUE(e->meta.truncated);
  EXPECT_EQ(e->wrist[2], Frame(2).wrist);
}

dataset::PoseVector TailAction(int j) { return {0.5f + 0.01f * j, 0.1f, 0.2f, 1, 0, 0, 0, 0.25f}; }

TEST(Spool, AnActionTailComesAfterTheFramesAndGoesIntoTheSealedFile) {
  const std::string dir = TempDir("tail");
  auto spool = Spool::Open(Options(dir));
  ASSERT_TRUE(spool.ok());
  auto w = (*spool)->Begin(Header("t"));
  ASSERT_TRUE(w.ok());
  EXPECT_EQ((*w)->AppendTailAction(TailAction(0)).code(), StatusCode::kFailedPrecondition);
  for (int t = 0; t < 3; ++t) ASSERT_TRUE((*w)->Append(Frame(t)).ok());
  dataset::PoseVector unsound = TailAction(0);
  unsound[3] = 0.5f;
  EXPECT_EQ((*w)->AppendTailAction(unsound).code(), StatusCode::kInvalidArgument);
  for (int j = 0; j < 2; ++j) ASSERT_TRUE((*w)->AppendTailAction(TailAction(j)).ok());
  EXPECT_EQ((*w)->Append(Frame(3)).code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ((*w)->frames(), 3u);
  EXPECT_EQ((*w)->tail_actions(), 2u);
  auto sealed = (*w)->Seal(false);
  ASSERT_TRUE(sealed.ok()) << sealed.status().ToString();
  EXPECT_EQ(sealed->frames, 3u);
  EXPECT_EQ(sealed->tail_actions, 2u);
  auto e = dataset::ReadEpisodeFile(sealed->file);
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  ASSERT_EQ(e->size(), 3u);
  EXPECT_EQ(e->action_tail, (std::vector<dataset::PoseVector>{TailAction(0), TailAction(1)}));
}

TEST(Spool, ACrashDuringTheActionTailSealsTheFramesWithEveryWholeTailAction) {
  const std::string dir = TempDir("tailcrash");
  {
    auto spool = Spool::Open(Options(dir));
    ASSERT_TRUE(spool.ok());
    auto w = (*spool)->Begin(Header("u"));
    ASSERT_TRUE(w.ok());
    for (int t = 0; t < 3; ++t) ASSERT_TRUE((*w)->Append(Frame(t)).ok());
    for (int j = 0; j < 4; ++j) ASSERT_TRUE((*w)->AppendTailAction(TailAction(j)).ok());
  }
  {  // half a fifth tail record
    std::ofstream log(dir + "/a-st1-u/frames.log", std::ios::binary | std::ios::app);
    const char torn[] = {0x48, 0x53, 0x50, 0x31, 0x20, 0, 0, 0, 1, 2, 3, 4, 3, 9, 9};
    log.write(torn, sizeof torn);
  }
  auto spool = Spool::Open(Options(dir));
  ASSERT_TRUE(spool.ok());
  auto rec = (*spool)->Recover();
  ASSERT_TRUE(rec.ok()) << rec.status().ToString();
  ASSERT_EQ(rec->ready.size(), 1u);
  EXPECT_EQ(rec->torn_bytes, 15u);
  EXPECT_EQ(rec->ready[0].frames, 3u);
  EXPECT_EQ(rec->ready[0].tail_actions, 4u);
  auto e = dataset::ReadEpisodeFile(rec->ready[0].file);
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  EXPECT_EQ(e->size(), 3u);
  ASSERT_EQ(e->action_tail.size(), 4u);
  EXPECT_EQ(e->action_tail[3], TailAction(3));
}

// A frame record after a tail record cannot come from a writer (Append refuses it): the log
// ends before it, as at a torn record, and recovery cuts it off.
TEST(Spool, AFrameRecordAfterTheActionTailEndsTheLogThere) {
  const std::string dir = TempDir("tailorder");
  {
    auto spool = Spool::Open(Options(dir));
    ASSERT_TRUE(spool.ok());
    auto w = (*spool)->Begin(Header("v"));
    ASSERT_TRUE(w.ok());
    for (int t = 0; t < 2; ++t) ASSERT_TRUE((*w)->Append(Frame(t)).ok());
    ASSERT_TRUE((*w)->AppendTailAction(TailAction(0)).ok());
  }
  const std::string log_path = dir + "/a-st1-v/frames.log";
  std::string bytes;
  {
    std::ifstream in(log_path, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  auto u32 = [&](size_t at) {
    uint32_t v = 0;
    for (int i = 0; i < 4; ++i) v |= uint32_t{static_cast<uint8_t>(bytes[at + i])} << (8 * i);
    return v;
  };
  const size_t header_len = 13 + u32(4);
  const size_t frame_len = 13 + u32(header_len + 4);
  const std::string frame_record = bytes.substr(header_len, frame_len);  // whole, CRC and all
  {
    std::ofstream log(log_path, std::ios::binary | std::ios::app);
    log.write(frame_record.data(), static_cast<std::streamsize>(frame_record.size()));
  }
  std::vector<dataset::PoseVector> tail;
  uint64_t whole = 0;
  auto frames = Spool::ReadFrames(dir + "/a-st1-v", nullptr, &whole, &tail);
  ASSERT_TRUE(frames.ok()) << frames.status().ToString();
  EXPECT_EQ(frames->size(), 2u);
  EXPECT_EQ(tail.size(), 1u);
  EXPECT_EQ(whole, bytes.size());
  auto spool = Spool::Open(Options(dir));
  ASSERT_TRUE(spool.ok());
  auto rec = (*spool)->Recover();
  ASSERT_TRUE(rec.ok()) << rec.status().ToString();
  ASSERT_EQ(rec->ready.size(), 1u);
  EXPECT_EQ(rec->torn_bytes, frame_record.size());
  EXPECT_EQ(rec->ready[0].frames, 2u);
  EXPECT_EQ(rec->ready[0].tail_actions, 1u);
}

TEST(Spool, AFlippedByteEndsTheLogAtTheFrameBeforeIt) {
  const std::string dir = TempDir("crc");
  uint64_t size_after_two = 0;
  {
    auto spool = Spool::Open(Options(dir));
    ASSERT_TRUE(spool.ok());
    auto w = (*spool)->Begin(Header("z"));
    ASSERT_TRUE(w.ok());
    for (int t = 0; t < 2; ++t) ASSERT_TRUE((*w)->Append(Frame(t)).ok());
    size_after_two = (*w)->bytes();
    for (int t = 2; t < 4; ++t) ASSERT_TRUE((*w)->Append(Frame(t)).ok());
  }
  {
    std::fstream log(dir + "/a-st1-z/frames.log", std::ios::binary | std::ios::in | std::ios::out);
    log.seekp(static_cast<std::streamoff>(size_after_two + 40));
    log.put(static_cast<char>(0x5a));
  }
  auto spool = Spool::Open(Options(dir));
  ASSERT_TRUE(spool.ok());
  auto rec = (*spool)->Recover();
  ASSERT_TRUE(rec.ok());
  ASSERT_EQ(rec->ready.size(), 1u);
  EXPECT_EQ(rec->ready[0].frames, 2u);
}

// A segment needs 2 frames: cut logs with none or one whole frame are removed.
TEST(Spool, ACutSegmentWithFewerThanTwoWholeFramesIsRemovedAndItsLeaseListed) {
  const std::string dir = TempDir("empty");
  {
    auto spool = Spool::Open(Options(dir));
    ASSERT_TRUE(spool.ok());
    auto w = (*spool)->Begin(Header("e"));
    ASSERT_TRUE(w.ok());
    auto one = (*spool)->Begin(Header("o"));
    ASSERT_TRUE(one.ok());
    ASSERT_TRUE((*one)->Append(Frame(0)).ok());
  }
  auto spool = Spool::Open(Options(dir));
  ASSERT_TRUE(spool.ok());
  auto rec = (*spool)->Recover();
  ASSERT_TRUE(rec.ok());
  EXPECT_TRUE(rec->ready.empty());
  ASSERT_EQ(rec->discarded.size(), 2u);
  EXPECT_EQ(rec->discarded[0].lease_id, "lease-1");
  EXPECT_FALSE(fs::exists(dir + "/a-st1-e"));
  EXPECT_FALSE(fs::exists(dir + "/a-st1-o"));
}

TEST(Spool, RemovedAfterTheAckAndACutRemovalIsFinishedAtTheNextStart) {
  const std::string dir = TempDir("ack");
  auto spool = Spool::Open(Options(dir));
  ASSERT_TRUE(spool.ok());
  for (const char* id : {"p", "q"}) {
    auto w = (*spool)->Begin(Header(id));
    ASSERT_TRUE(w.ok());
    ASSERT_TRUE((*w)->Append(Frame(0)).ok());
    ASSERT_TRUE((*w)->Seal(false).ok());
  }
  auto rec = (*spool)->Recover();
  ASSERT_TRUE(rec.ok());
  ASSERT_EQ(rec->ready.size(), 2u);
  ASSERT_TRUE((*spool)->Remove(rec->ready[0], "{}").ok());
  EXPECT_FALSE(fs::exists(rec->ready[0].dir));
  // A removal cut after acked.json was written: the next start finishes it.
  std::ofstream(rec->ready[1].dir + "/acked.json") << "{}";
  auto again = (*spool)->Recover();
  ASSERT_TRUE(again.ok());
  EXPECT_TRUE(again->ready.empty());
  EXPECT_FALSE(fs::exists(rec->ready[1].dir));
}

TEST(Spool, UnsoundFramesAreRefusedAndNothingOfThemIsWritten) {
  const std::string dir = TempDir("bad");
  auto spool = Spool::Open(Options(dir));
  ASSERT_TRUE(spool.ok());
  auto w = (*spool)->Begin(Header("b"));
  ASSERT_TRUE(w.ok());
  const uint64_t before = (*w)->bytes();
  SpoolFrame nan = Frame(0);
  nan.qpos[0] = std::nanf("");
  EXPECT_EQ((*w)->Append(nan).code(), StatusCode::kInvalidArgument);
  SpoolFrame jump = Frame(0);
  jump.action[3] = 2.0f;  // not a unit quaternion
  EXPECT_EQ((*w)->Append(jump).code(), StatusCode::kInvalidArgument);
  SpoolFrame blind = Frame(0);
  blind.wrist.clear();
  EXPECT_EQ((*w)->Append(blind).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ((*w)->bytes(), before);
  EXPECT_EQ((*w)->frames(), 0u);
}

TEST(Spool, ASecondStationOnTheSameSpoolIsRefused) {
  const std::string dir = TempDir("lock");
  auto first = Spool::Open(Options(dir));
  ASSERT_TRUE(first.ok());
  auto second = Spool::Open(Options(dir));
  EXPECT_EQ(second.status().code(), StatusCode::kFailedPrecondition);
}

TEST(Spool, NoSegmentStartsBelowTheFreeSpaceFloor) {
  const std::string dir = TempDir("full");
  SpoolOptions o = Options(dir);
  o.min_free_bytes = uint64_t{1} << 62;
  auto spool = Spool::Open(o);
  ASSERT_TRUE(spool.ok());
  auto w = (*spool)->Begin(Header("f"));
  EXPECT_EQ(w.status().code(), StatusCode::kResourceExhausted);
  EXPECT_NE(w.status().message().find("spool disk full"), std::string::npos);
}

// A real full disk (a 1 MiB tmpfs; root only): appends stop with RESOURCE_EXHAUSTED and the
// log keeps every frame appended before; the seal, which needs as much room again, fails and
// gives back what it had written; once there is room, Reseal() seals exactly those frames.
TEST(Spool, ADiskFullMidSegmentKeepsEveryWholeFrameAndTheSegmentSealsOnceThereIsRoom) {
  const std::string dir = TempDir("enospc");
  testing::Tmpfs disk(dir, "1m");
  if (!disk.ok()) GTEST_SKIP() << "needs a tmpfs mount: " << disk.error();
  SpoolOptions o = Options(dir);
  o.min_free_bytes = 0;  // no floor: write until the disk itself is full
  auto spool = Spool::Open(o);
  ASSERT_TRUE(spool.ok()) << spool.status().ToString();
  auto w = (*spool)->Begin(Header("d"));
  ASSERT_TRUE(w.ok()) << w.status().ToString();
  std::vector<SpoolFrame> appended;
  Status last;
  for (int t = 0; t < 100 && last.ok(); ++t) {
    SpoolFrame f = Frame(t);
    // About 16 frames fill the disk; bytes that no compression could shrink.
    f.wrist.resize(60000);
    uint32_t x = 2463534242u + static_cast<uint32_t>(t);
    for (uint8_t& b : f.wrist) {
      x ^= x << 13, x ^= x >> 17, x ^= x << 5;
      b = static_cast<uint8_t>(x);
    }
    last = (*w)->Append(f);
    if (last.ok()) appended.push_back(f);
  }
  ASSERT_FALSE(last.ok()) << "a 1 MiB disk took 100 frames of 60 KB";
  EXPECT_EQ(last.code(), StatusCode::kResourceExhausted) << last.ToString();
  ASSERT_GE(appended.size(), 2u);
  const std::string segment_dir = (*w)->dir();
  auto logged = Spool::ReadFrames(segment_dir);
  ASSERT_TRUE(logged.ok()) << logged.status().ToString();
  ASSERT_EQ(logged->size(), appended.size());

  auto sealed = (*w)->Seal(/*truncated=*/true);
  ASSERT_FALSE(sealed.ok()) << "the seal found room for a second copy on a full disk";
  EXPECT_FALSE(fs::exists(segment_dir + "/segment.hdf5.partial"));
  EXPECT_FALSE(fs::exists(segment_dir + "/segment.hdf5"));
  EXPECT_FALSE(fs::exists(segment_dir + "/sealed.json"));

  ASSERT_TRUE(disk.Resize("8m"));
  auto again = (*spool)->Reseal(segment_dir, /*truncated=*/true);
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  EXPECT_EQ(again->frames, appended.size());
  EXPECT_TRUE(again->truncated);
  auto e = dataset::ReadEpisodeFile(again->file);
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  ASSERT_EQ(e->size(), appended.size());
  for (size_t i = 0; i < appended.size(); ++i) {
    EXPECT_EQ(e->qpos[i], appended[i].qpos) << "frame " << i;
    EXPECT_EQ(e->wrist[i], appended[i].wrist) << "frame " << i;
  }
  // Sealed already: the same segment again, not a second seal.
  auto twice = (*spool)->Reseal(segment_dir, /*truncated=*/true);
  ASSERT_TRUE(twice.ok()) << twice.status().ToString();
  EXPECT_EQ(twice->sha256, again->sha256);
}

}  // namespace
}  // namespace hilumi::stations
