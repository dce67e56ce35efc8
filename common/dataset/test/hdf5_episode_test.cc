#include "hilumi/dataset/hdf5_episode.h"

#include <gtest/gtest.h>
#include <hdf5.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <thread>

#include "../src/episode_reader.h"
#include "hilumi/base/file_util.h"
#include "hilumi/base/sha256.h"
#include "hilumi/dataset/image.h"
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

TEST(Hdf5Episode, ParsingBytesGivesWhatReadingTheFileGives) {
  const std::string path = FreshDir("bytes") + "/episode_m.hdf5";
  ASSERT_TRUE(WriteEpisodeFile(path, MakeTestEpisode("m", 7)).ok());
  const std::string bytes = *ReadFileBytes(path, kMaxEpisodeFileBytes);
  auto from_bytes = ParseEpisode(bytes, "memory");
  auto from_file = ReadEpisodeFile(path);
  ASSERT_TRUE(from_bytes.ok()) << from_bytes.status().ToString();
  ASSERT_TRUE(from_file.ok());
  EXPECT_EQ(from_bytes->qpos, from_file->qpos);
  EXPECT_EQ(from_bytes->wrist, from_file->wrist);
  EXPECT_EQ(from_bytes->meta.task, from_file->meta.task);
  EXPECT_EQ(ParseEpisodeHeader(bytes, "memory")->frames, 7u);
  EXPECT_TRUE(InspectEpisode(bytes).defects.empty());
}

herr_t CountingHandler(hid_t, void* calls) {
  ++*static_cast<int*>(calls);
  return 0;
}

// The library used to switch HDF5's error printing off for the whole process, for good.
TEST(Hdf5Episode, TheProcessesOwnHdf5ErrorHandlerIsRestoredAfterEachCall) {
  H5E_auto2_t original_func = nullptr;
  void* original_data = nullptr;
  H5Eget_auto2(H5E_DEFAULT, &original_func, &original_data);
  int calls = 0;
  H5Eset_auto2(H5E_DEFAULT, CountingHandler, &calls);
  const std::string path = FreshDir("handler") + "/episode_e.hdf5";
  ASSERT_TRUE(WriteEpisodeFile(path, MakeTestEpisode("e", 3)).ok());
  std::filesystem::resize_file(path, std::filesystem::file_size(path) / 2);
  EXPECT_FALSE(ReadEpisodeFile(path).ok());  // fails inside HDF5
  H5E_auto2_t after_func = nullptr;
  void* after_data = nullptr;
  H5Eget_auto2(H5E_DEFAULT, &after_func, &after_data);
  H5Eset_auto2(H5E_DEFAULT, original_func, original_data);
  EXPECT_EQ(after_func, &CountingHandler);
  EXPECT_EQ(after_data, &calls);
  EXPECT_EQ(calls, 0);  // and nothing was printed through it while hilumi read the file
}

std::vector<uint8_t> NoiseJpeg(int seed, int side) {
  cv::Mat img(side, side, CV_8UC3);
  cv::randu(img, cv::Scalar::all(seed), cv::Scalar::all(255));
  std::vector<uint8_t> out;
  cv::imencode(".jpg", img, out, {cv::IMWRITE_JPEG_QUALITY, 90});
  return out;
}

// libjpeg warns "Corrupt JPEG data" and OpenCV returns an image anyway; the old check
// printed the warning on stderr (even with --json) and reported the file as sound.
TEST(Hdf5Episode, CorruptJpegDataIsADefectAndNothingIsPrinted) {
  const std::string dir = FreshDir("corruptjpeg");
  Episode e = MakeTestEpisode("c", 4);
  std::vector<uint8_t> jpeg = NoiseJpeg(1, 64);
  // Junk between the last scan and the end-of-image marker FF D9.
  jpeg.insert(jpeg.end() - 2, 10, 0x11);
  e.wrist[2] = jpeg;
  const std::string path = dir + "/episode_c.hdf5";
  ASSERT_TRUE(WriteEpisodeFile(path, e).ok());
  ::testing::internal::CaptureStderr();
  const auto defects = FindEpisodeDefects(path);
  const std::string printed = ::testing::internal::GetCapturedStderr();
  EXPECT_TRUE(HasDefectContaining(defects,
                                  "/observations/images/wrist[2]: decodes only with a warning: "
                                  "Corrupt JPEG data:"))
      << ::testing::PrintToString(defects);
  EXPECT_TRUE(HasDefectContaining(defects, "extraneous bytes before marker 0xd9"))
      << ::testing::PrintToString(defects);
  EXPECT_EQ(defects.size(), 1u);
  EXPECT_EQ(printed, "");
}

// An attribute stored as an array used to be read into a single int64: a buffer overrun.
TEST(Hdf5Episode, AttributeStoredAsAnArrayIsADefect) {
  const std::string path = FreshDir("arrayattr") + "/episode_a.hdf5";
  ASSERT_TRUE(WriteEpisodeFile(path, MakeTestEpisode("a", 3)).ok());
  {
    const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    ASSERT_GE(file, 0);
    ASSERT_GE(H5Adelete(file, "round"), 0);
    const hsize_t four = 4;
    const hid_t space = H5Screate_simple(1, &four, nullptr);
    const hid_t attr = H5Acreate2(file, "round", H5T_STD_I64LE, space, H5P_DEFAULT, H5P_DEFAULT);
    const int64_t values[4] = {1, 2, 3, 4};
    ASSERT_GE(H5Awrite(attr, H5T_NATIVE_INT64, values), 0);
    H5Aclose(attr);
    H5Sclose(space);
    H5Fclose(file);
  }
  const auto defects = FindEpisodeDefects(path);
  EXPECT_TRUE(HasDefectContaining(defects, "@round: attribute round: expected a single value"))
      << ::testing::PrintToString(defects);
}

// A shape that claims far more frames than the file stores used to be allocated as claimed.
TEST(Hdf5Episode, ArrayClaimingMoreDataThanTheFileStoresIsADefect) {
  const std::string path = FreshDir("unstored") + "/episode_u.hdf5";
  ASSERT_TRUE(WriteEpisodeFile(path, MakeTestEpisode("u", 3)).ok());
  {
    const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    ASSERT_GE(file, 0);
    ASSERT_GE(H5Ldelete(file, "/observations/qpos", H5P_DEFAULT), 0);
    const hsize_t dims[2] = {hsize_t{1} << 40, 8};
    const hid_t space = H5Screate_simple(2, dims, nullptr);
    const hid_t ds = H5Dcreate2(file, "/observations/qpos", H5T_IEEE_F32LE, space, H5P_DEFAULT,
                                H5P_DEFAULT, H5P_DEFAULT);
    ASSERT_GE(ds, 0);  // never written: no storage is allocated
    H5Dclose(ds);
    H5Sclose(space);
    H5Fclose(file);
  }
  const auto defects = FindEpisodeDefects(path);
  EXPECT_TRUE(HasDefectContaining(defects, "/observations/qpos: its shape needs"))
      << ::testing::PrintToString(defects);
  EXPECT_FALSE(ReadEpisodeFile(path).ok());
}

// The action tail: kept as written, absent (no /action_tail dataset) when empty, checked
// like the actions, and a malformed one in a file is a defect naming it.
TEST(Hdf5Episode, AnActionTailRoundTripsAndAFileWithoutOneHasNoTailDataset) {
  const std::string dir = FreshDir("tail");
  Episode e = MakeTestEpisode("t", 4);
  for (int j = 0; j < 3; ++j)
    e.action_tail.push_back({0.05f + 0.01f * j, 0.1f, 0.2f, 1, 0, 0, 0, 1});
  ASSERT_TRUE(WriteEpisodeFile(dir + "/with.hdf5", e).ok());
  auto back = ReadEpisodeFile(dir + "/with.hdf5");
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(back->action_tail, e.action_tail);
  EXPECT_EQ(back->action, e.action);
  EXPECT_TRUE(FindEpisodeDefects(dir + "/with.hdf5").empty());

  e.action_tail.clear();
  ASSERT_TRUE(WriteEpisodeFile(dir + "/without.hdf5", e).ok());
  back = ReadEpisodeFile(dir + "/without.hdf5");
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_TRUE(back->action_tail.empty());
  for (const char* name : {"with", "without"}) {
    const hid_t file = H5Fopen((dir + "/" + name + ".hdf5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    ASSERT_GE(file, 0);
    EXPECT_EQ(H5Lexists(file, "/action_tail", H5P_DEFAULT) > 0, std::string(name) == "with");
    H5Fclose(file);
  }
}

TEST(Hdf5Episode, AnUnsoundOrOverlongActionTailIsRefusedOnWriteAndAMisshapenOneIsADefect) {
  const std::string dir = FreshDir("badtail");
  Episode e = MakeTestEpisode("b", 3);
  e.action_tail.push_back({0.1f, 0.1f, 0.2f, 0.5f, 0, 0, 0, 1});  // quaternion off unit
  Status st = WriteEpisodeFile(dir + "/a.hdf5", e);
  EXPECT_NE(st.message().find("action_tail[0]"), std::string::npos) << st.ToString();
  e.action_tail.assign(kMaxActionTail + 1, {0.1f, 0.1f, 0.2f, 1, 0, 0, 0, 1});
  st = WriteEpisodeFile(dir + "/b.hdf5", e);
  EXPECT_NE(st.message().find("action tail of 1025 actions"), std::string::npos) << st.ToString();
  EXPECT_FALSE(std::filesystem::exists(dir + "/a.hdf5") ||
               std::filesystem::exists(dir + "/b.hdf5"));

  const std::string path = dir + "/episode_c.hdf5";
  ASSERT_TRUE(WriteEpisodeFile(path, MakeTestEpisode("c", 3)).ok());
  {
    const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    ASSERT_GE(file, 0);
    const hsize_t dims[2] = {2, 7};  // seven columns, not eight
    const hid_t space = H5Screate_simple(2, dims, nullptr);
    const hid_t ds = H5Dcreate2(file, "/action_tail", H5T_IEEE_F32LE, space, H5P_DEFAULT,
                                H5P_DEFAULT, H5P_DEFAULT);
    ASSERT_GE(ds, 0);
    const float zeros[14] = {};
    ASSERT_GE(H5Dwrite(ds, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, zeros), 0);
    H5Dclose(ds);
    H5Sclose(space);
    H5Fclose(file);
  }
  const auto defects = FindEpisodeDefects(path);
  EXPECT_TRUE(HasDefectContaining(defects, "/action_tail: shape (2, 7), expected (T, 8)"))
      << ::testing::PrintToString(defects);
  EXPECT_FALSE(ReadEpisodeFile(path).ok());
}

TEST(EpisodeId, RejectsPathCharacters) {
  EXPECT_FALSE(ValidateEpisodeId("../x").ok());
  EXPECT_FALSE(ValidateEpisodeId("").ok());
  EXPECT_TRUE(ValidateEpisodeId("r1-site_a.07").ok());
}

}  // namespace
}  // namespace hilumi::dataset

// The reader's child process: what happens when HDF5 crashes or hangs inside it.
namespace hilumi::dataset {
namespace {

class IsolatedReaderTest : public ::testing::Test {
 protected:
  void TearDown() override { SetIsolatedReaderHooks({}); }
  std::string ValidFileBytes() {
    const std::string path = testing::FreshDir("isolated") + "/episode_i.hdf5";
    EXPECT_TRUE(WriteEpisodeFile(path, testing::MakeTestEpisode("i", 4)).ok());
    return *ReadFileBytes(path, kMaxEpisodeFileBytes);
  }
};

void CrashNow() { std::raise(SIGSEGV); }
void HangNow() { ::sleep(30); }

// The reader program replaced by a shell that kills itself with SIGSEGV / sleeps.
const std::vector<std::string> kCrashingReader = {"/bin/sh", "-c", "kill -SEGV $$", "sh"};
const std::vector<std::string> kHangingReader = {"/bin/sh", "-c", "sleep 30", "sh"};

TEST_F(IsolatedReaderTest, ACrashOfTheReaderProgramIsADefectOfTheFileNotOfTheProcess) {
  IsolatedReaderHooks hooks;
  hooks.reader_command = kCrashingReader;
  SetIsolatedReaderHooks(hooks);
  const EpisodeInspection inspection = InspectEpisode(ValidFileBytes());
  ASSERT_EQ(inspection.defects.size(), 1u);
  EXPECT_NE(inspection.defects[0].find("HDF5 crashed reading it (signal 11"), std::string::npos)
      << inspection.defects[0];
  EXPECT_FALSE(inspection.header.has_value());
  EXPECT_FALSE(inspection.reader_failed);
}

TEST_F(IsolatedReaderTest, AReaderProgramThatDoesNotFinishIsKilledAtTheDeadline) {
  IsolatedReaderHooks hooks;
  hooks.reader_command = kHangingReader;
  hooks.deadline_ms = 300;
  SetIsolatedReaderHooks(hooks);
  const auto start = std::chrono::steady_clock::now();
  auto episode = ParseEpisode(ValidFileBytes(), "slow.hdf5");
  const auto took = std::chrono::steady_clock::now() - start;
  ASSERT_FALSE(episode.ok());
  EXPECT_NE(episode.status().message().find("did not finish reading it within"), std::string::npos)
      << episode.status().message();
  EXPECT_LT(took, std::chrono::seconds(10));
}

TEST_F(IsolatedReaderTest, AMissingReaderProgramIsNamedWithHowToProvideIt) {
  IsolatedReaderHooks hooks;
  hooks.reader_command = {"/nonexistent/hilumi-episode-reader"};
  SetIsolatedReaderHooks(hooks);
  const EpisodeInspection inspection = InspectEpisode(ValidFileBytes());
  ASSERT_EQ(inspection.defects.size(), 1u);
  const std::string& d = inspection.defects[0];
  EXPECT_NE(d.find("cannot start the HDF5 reader program /nonexistent/hilumi-episode-reader: No "
                   "such file or directory"),
            std::string::npos)
      << d;
  EXPECT_NE(d.find("HILUMI_EPISODE_READER"), std::string::npos) << d;
  // Not the file's fault: flagged, and reading it fails UNAVAILABLE, not DATA_LOSS.
  EXPECT_TRUE(inspection.reader_failed);
  EXPECT_FALSE(inspection.header.has_value());
  auto episode = ParseEpisode(ValidFileBytes(), "e.hdf5");
  ASSERT_FALSE(episode.ok());
  EXPECT_EQ(episode.status().code(), StatusCode::kUnavailable) << episode.status().ToString();
}

// RunEpisodeReader() exits 2 when it cannot take its input and 3 when it
// cannot send its answer: neither is the file's fault. Any other failing
// exit status is (libhdf5 aborting on a corrupt file).
TEST_F(IsolatedReaderTest, ReaderExitStatusesTwoAndThreeAreNotDefectsOfTheFile) {
  for (const char* code : {"2", "3"}) {
    IsolatedReaderHooks hooks;
    hooks.reader_command = {"/bin/sh", "-c", std::string("exit ") + code, "sh"};
    SetIsolatedReaderHooks(hooks);
    const EpisodeInspection inspection = InspectEpisode(ValidFileBytes());
    EXPECT_TRUE(inspection.reader_failed) << code;
    ASSERT_EQ(inspection.defects.size(), 1u);
    EXPECT_NE(inspection.defects[0].find(std::string("(exit status ") + code +
                                         "); not a defect of the file"),
              std::string::npos)
        << inspection.defects[0];
    auto header = ParseEpisodeHeader(ValidFileBytes(), "e.hdf5");
    ASSERT_FALSE(header.ok());
    EXPECT_EQ(header.status().code(), StatusCode::kUnavailable) << header.status().ToString();
  }
  IsolatedReaderHooks hooks;
  hooks.reader_command = {"/bin/sh", "-c", "exit 1", "sh"};
  SetIsolatedReaderHooks(hooks);
  const EpisodeInspection inspection = InspectEpisode(ValidFileBytes());
  EXPECT_FALSE(inspection.reader_failed);
  ASSERT_EQ(inspection.defects.size(), 1u);
  EXPECT_NE(inspection.defects[0].find("the HDF5 reader failed on it (exit status 1)"),
            std::string::npos)
      << inspection.defects[0];
  auto header = ParseEpisodeHeader(ValidFileBytes(), "e.hdf5");
  ASSERT_FALSE(header.ok());
  EXPECT_EQ(header.status().code(), StatusCode::kDataLoss) << header.status().ToString();
}

// A reader program of an older build answers with the old format's magic ("HEE1"): that is
// the reader's failure (UNAVAILABLE, try again with the right program), not the file's.
TEST_F(IsolatedReaderTest, AnAnswerInAnotherWireFormatIsTheReadersFailureNotTheFiles) {
  IsolatedReaderHooks hooks;
  hooks.reader_command = {"/bin/sh", "-c", "printf '1EEH\\000\\000\\000\\000rest'", "sh"};
  SetIsolatedReaderHooks(hooks);
  const EpisodeInspection inspection = InspectEpisode(ValidFileBytes());
  EXPECT_TRUE(inspection.reader_failed);
  ASSERT_EQ(inspection.defects.size(), 1u);
  EXPECT_NE(inspection.defects[0].find("answers in another format"), std::string::npos)
      << inspection.defects[0];
  auto header = ParseEpisodeHeader(ValidFileBytes(), "e.hdf5");
  ASSERT_FALSE(header.ok());
  EXPECT_EQ(header.status().code(), StatusCode::kUnavailable) << header.status().ToString();
}

TEST_F(IsolatedReaderTest, HilumiEpisodeReaderInTheEnvironmentIsTheProgramStarted) {
  ::setenv("HILUMI_EPISODE_READER", "/nonexistent/from-env", 1);
  const EpisodeInspection inspection = InspectEpisode(ValidFileBytes());
  ::unsetenv("HILUMI_EPISODE_READER");
  ASSERT_EQ(inspection.defects.size(), 1u);
  EXPECT_NE(inspection.defects[0].find("/nonexistent/from-env"), std::string::npos)
      << inspection.defects[0];
  // Unset again, the build's reader reads the file.
  EXPECT_TRUE(InspectEpisode(ValidFileBytes()).defects.empty());
}

TEST_F(IsolatedReaderTest, TheReaderProgramRefusesUnknownArgumentsAndInputNotARegularFile) {
  const std::string reader = HILUMI_EPISODE_READER_BUILD_PATH;
  auto status_of = [&](const std::string& input, const std::string& args) {
    const int rc = std::system((input + " | " + reader + " " + args + " >/dev/null 2>&1").c_str());
    return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  };
  EXPECT_EQ(status_of("true", "--help"), 0);
  EXPECT_EQ(status_of("true", "--bogus"), 2);
  EXPECT_EQ(status_of("echo not-a-file", ""), 2);  // standard input must be a regular file
  EXPECT_EQ(status_of("true", "--images"), 2);
}

// Four threads read 10 episodes each while two others allocate without pause: every one of
// the 40 reads gives the episode. (That the reads overlap in time is not checked.)
TEST_F(IsolatedReaderTest, FourThreadsReadingWhileTwoAllocateAllGetTheEpisode) {
  const std::string bytes = ValidFileBytes();
  std::atomic<bool> stop{false};
  std::vector<std::thread> churn;
  for (int t = 0; t < 2; ++t) {
    churn.emplace_back([&stop] {
      while (!stop.load()) {
        std::vector<std::unique_ptr<char[]>> blocks;
        for (size_t size = 16; size < (size_t{1} << 20); size *= 3) {
          blocks.emplace_back(new char[size]);
        }
      }
    });
  }
  std::atomic<int> good{0};
  std::vector<std::thread> readers;
  for (int t = 0; t < 4; ++t) {
    readers.emplace_back([&] {
      for (int i = 0; i < 10; ++i) {
        auto episode = ParseEpisode(bytes, "shared.hdf5");
        if (episode.ok() && episode->qpos.size() == 4) ++good;
      }
    });
  }
  for (auto& r : readers) r.join();
  stop = true;
  for (auto& c : churn) c.join();
  EXPECT_EQ(good.load(), 40);
}

// The forked child (IsolatedReaderHooks::fork_child, the fuzzer's way).
TEST_F(IsolatedReaderTest, ACrashInAForkedChildIsADefectOfTheFile) {
  IsolatedReaderHooks hooks;
  hooks.fork_child = true;
  hooks.child_start = CrashNow;
  SetIsolatedReaderHooks(hooks);
  const EpisodeInspection inspection = InspectEpisode(ValidFileBytes());
  ASSERT_EQ(inspection.defects.size(), 1u);
  // Plain builds see the signal; the sanitizers' SEGV handlers turn it into an exit status
  // (ASan's 1, TSan's 66).
  const std::string& d = inspection.defects[0];
  EXPECT_TRUE(d.find("HDF5 crashed reading it (signal 11") != std::string::npos ||
              d.find("the HDF5 reader failed on it (exit status 1)") != std::string::npos ||
              d.find("the HDF5 reader failed on it (exit status 66)") != std::string::npos)
      << d;
  EXPECT_FALSE(inspection.header.has_value());
}

TEST_F(IsolatedReaderTest, AForkedChildThatDoesNotFinishIsKilledAtTheDeadline) {
  IsolatedReaderHooks hooks;
  hooks.fork_child = true;
  hooks.child_start = HangNow;
  hooks.deadline_ms = 300;
  SetIsolatedReaderHooks(hooks);
  auto episode = ParseEpisode(ValidFileBytes(), "slow.hdf5");
  ASSERT_FALSE(episode.ok());
  EXPECT_NE(episode.status().message().find("did not finish reading it within"), std::string::npos)
      << episode.status().message();
}

TEST_F(IsolatedReaderTest, AForkedChildReadsAValidFile) {
  IsolatedReaderHooks hooks;
  hooks.fork_child = true;
  SetIsolatedReaderHooks(hooks);
  auto episode = ParseEpisode(ValidFileBytes(), "forked.hdf5");
  ASSERT_TRUE(episode.ok()) << episode.status().ToString();
  EXPECT_EQ(episode->qpos.size(), 4u);
}

TEST_F(IsolatedReaderTest, WireFormatRoundTripsAndRefusesDamagedAnswers) {
  LoadedEpisode in;
  in.episode = testing::MakeTestEpisode("w", 3);
  in.episode.action_tail = {{0.3f, 0.1f, 0.2f, 1, 0, 0, 0, 0.25f}};
  in.defects = {"a", "bc"};
  in.header_ok = true;
  const std::string wire = SerializeLoadedEpisode(in);
  LoadedEpisode out;
  ASSERT_TRUE(DeserializeLoadedEpisode(wire, out));
  EXPECT_EQ(out.defects, in.defects);
  EXPECT_TRUE(out.header_ok);
  EXPECT_EQ(out.episode.qpos, in.episode.qpos);
  EXPECT_EQ(out.episode.third, in.episode.third);
  EXPECT_EQ(out.episode.action_tail, in.episode.action_tail);
  EXPECT_EQ(out.episode.meta.task, in.episode.meta.task);
  for (size_t cut : {size_t{0}, size_t{7}, wire.size() / 2, wire.size() - 1}) {
    LoadedEpisode partial;
    EXPECT_FALSE(DeserializeLoadedEpisode(std::string_view(wire).substr(0, cut), partial)) << cut;
  }
  std::string longer = wire + "x";
  EXPECT_FALSE(DeserializeLoadedEpisode(longer, out));
}

// The inputs the fuzzer found: libhdf5 itself overflows buffers, crashes or allocates
// gigabytes on them (H5HG_read, H5MM_strdup, H5C_protect, H5T__conv_vlen, H5O attribute
// lookup). Whatever libhdf5 does with one, hilumi reports the file, no more.
TEST_F(IsolatedReaderTest, TheLibhdf5CrashesFoundByTheFuzzerAreContained) {
  const std::string dir = std::string(HILUMI_SOURCE_DIR) + "/tests/fuzz/regressions/episode";
  size_t files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    SCOPED_TRACE(entry.path().filename().string());
    const auto bytes = ReadFileBytes(entry.path().string(), kMaxEpisodeFileBytes);
    ASSERT_TRUE(bytes.ok()) << bytes.status().ToString();
    EXPECT_FALSE(InspectEpisode(*bytes).defects.empty());
    EXPECT_FALSE(ParseEpisode(*bytes, "regression").ok());
    ++files;
  }
  EXPECT_GE(files, 8u);
}

}  // namespace
}  // namespace hilumi::dataset
