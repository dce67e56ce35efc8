// The camera + UDP tracker source, with video files as cameras (OpenCV's own MJPEG AVI
// writer and reader) and datagrams sent from the test on loopback.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>
#include <thread>

#include "hilumi/stations/sources.h"
#include "hilumi/testing/temp_dir.h"

namespace hilumi::stations {
namespace {

using namespace std::chrono_literals;

// A 320x240 MJPEG AVI of `frames` frames at `fps`.
std::string Video(const std::string& dir, const std::string& name, int frames, double fps = 30) {
  const std::string path = dir + "/" + name + ".avi";
  cv::VideoWriter w(path, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), fps, cv::Size(320, 240));
  EXPECT_TRUE(w.isOpened()) << path;
  for (int i = 0; i < frames; ++i) {
    w.write(cv::Mat(240, 320, CV_8UC3, cv::Scalar(10 * i % 255, 80, 160)));
  }
  return path;
}

class Tracker {
 public:
  explicit Tracker(uint16_t port) : fd_(::socket(AF_INET, SOCK_DGRAM, 0)) {
    addr_.sin_family = AF_INET;
    addr_.sin_port = htons(port);
    ::inet_pton(AF_INET, "127.0.0.1", &addr_.sin_addr);
  }
  ~Tracker() { ::close(fd_); }
  void Send(const std::string& text) {
    ::sendto(fd_, text.data(), text.size(), 0, reinterpret_cast<sockaddr*>(&addr_), sizeof addr_);
  }

 private:
  int fd_;
  sockaddr_in addr_{};
};

TEST(CaptureSource, FramesCarryTheNearestTrackerPoseAndTheOperatorsDoneButton) {
  const std::string dir = hilumi::testing::FreshTempDir("capture_source");
  CaptureSourceOptions o;
  o.wrist_camera = Video(dir, "wrist", 100);  // 3.3 s: longer than the test
  o.third_camera = Video(dir, "third", 100);
  o.max_pose_age_ms = 200;
  auto source = CaptureSource::Create(o);
  ASSERT_TRUE(source.ok()) << source.status().ToString();
  Tracker tracker((*source)->port());

  // No pose yet: the frame is unusable, and says why.
  auto f = (*source)->Next();
  ASSERT_TRUE(f.ok());
  EXPECT_NE(f->problem.find("tracker silent"), std::string::npos) << f->problem;

  tracker.Send(R"({"p": [0.1, 0.2, 0.3], "q": [1, 0, 0, 0], "g": 0.5})");
  tracker.Send("not json");
  tracker.Send(R"({"p": [0.1, 0.2], "q": [1, 0, 0, 0], "g": 0.5})");       // two coordinates
  tracker.Send(R"({"p": [0.1, 0.2, 0.3], "q": [2, 0, 0, 0], "g": 0.5})");  // not unit
  std::this_thread::sleep_for(50ms);
  tracker.Send(R"({"p": [0.4, 0.2, 0.3], "q": [1, 0, 0, 0], "g": 0.25, "done": true})");
  std::this_thread::sleep_for(20ms);
  f = (*source)->Next();
  ASSERT_TRUE(f.ok());
  EXPECT_TRUE(f->problem.empty()) << f->problem;
  EXPECT_FLOAT_EQ(f->pose[0], 0.4f);  // the newer pose is the nearer one
  EXPECT_FLOAT_EQ(f->pose[7], 0.25f);
  EXPECT_TRUE(f->subtask_done);
  EXPECT_EQ((*source)->bad_datagrams(), 3u);
  // Both images resized to 224x224 and JPEG-encoded.
  for (const auto* bytes : {&f->wrist, &f->third}) {
    const cv::Mat img = cv::imdecode(*bytes, cv::IMREAD_COLOR);
    EXPECT_EQ(img.cols, 224);
    EXPECT_EQ(img.rows, 224);
  }
  f = (*source)->Next();
  ASSERT_TRUE(f.ok());
  EXPECT_FALSE(f->subtask_done);  // the button press counts once

  // The tracker goes quiet: after max_pose_age_ms the frames are unusable.
  std::this_thread::sleep_for(250ms);
  f = (*source)->Next();
  ASSERT_TRUE(f.ok());
  EXPECT_NE(f->problem.find("tracker silent for"), std::string::npos) << f->problem;
}

TEST(CaptureSource, ACameraThatEndsGivesUnusableFramesNotACrash) {
  const std::string dir = hilumi::testing::FreshTempDir("capture_source_end");
  CaptureSourceOptions o;
  o.wrist_camera = Video(dir, "wrist", 2);  // ends after 67 ms
  o.third_camera = Video(dir, "third", 100);
  o.max_frame_age_ms = 100;
  auto source = CaptureSource::Create(o);
  ASSERT_TRUE(source.ok()) << source.status().ToString();
  std::string problem;
  for (int i = 0; i < 20 && problem.empty(); ++i) {
    std::this_thread::sleep_for(30ms);
    auto f = (*source)->Next();
    ASSERT_TRUE(f.ok());
    if (f->problem.find("camera") != std::string::npos) problem = f->problem;
  }
  EXPECT_NE(problem.find("camera '" + o.wrist_camera + "' gave no frame for"), std::string::npos)
      << problem;
}

// With cameras that deliver one frame per second, once a camera's newest frame is older than
// max_frame_age_ms the station frame is unusable and says for how long; Next() returns at
// once meanwhile (a file's read never blocks, so this does not show that a blocking read
// is kept off the caller's thread: that is by construction, CameraGrabber).
TEST(CaptureSource, AFrameOlderThanMaxFrameAgeMakesTheStationFrameUnusable) {
  const std::string dir = hilumi::testing::FreshTempDir("capture_source_slow");
  CaptureSourceOptions o;
  o.wrist_camera = Video(dir, "wrist", 10, 1.0);
  o.third_camera = Video(dir, "third", 10, 1.0);
  o.max_frame_age_ms = 150;
  auto source = CaptureSource::Create(o);
  ASSERT_TRUE(source.ok()) << source.status().ToString();
  auto slowest = std::chrono::steady_clock::duration::zero();
  std::string problem;
  const auto start = std::chrono::steady_clock::now();
  for (int i = 0; i < 20; ++i) {  // 20 x 25 ms: within the camera's first second
    const auto t0 = std::chrono::steady_clock::now();
    auto f = (*source)->Next();
    slowest = std::max(slowest, std::chrono::steady_clock::now() - t0);
    ASSERT_TRUE(f.ok());
    if (std::chrono::steady_clock::now() - start > 300ms) problem = f->problem;
    std::this_thread::sleep_for(25ms);
  }
  EXPECT_LT(slowest, 100ms);
  EXPECT_NE(problem.find("gave no frame for"), std::string::npos) << problem;
}

TEST(CaptureSource, RefusesMissingCamerasAndABadBindAddress) {
  CaptureSourceOptions o;
  o.wrist_camera = "/nonexistent/wrist.avi";
  o.third_camera = "/nonexistent/third.avi";
  EXPECT_EQ(CaptureSource::Create(o).status().code(), StatusCode::kNotFound);
  o.tracker_bind = "not-an-address";
  EXPECT_EQ(CaptureSource::Create(o).status().code(), StatusCode::kInvalidArgument);
  o.third_camera = "";
  EXPECT_EQ(CaptureSource::Create(o).status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace hilumi::stations
