#include "hilumi/stations/sources.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstring>
#include <ctime>
#include <deque>
#include <filesystem>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <thread>
#include <tuple>

#include "hilumi/base/file_util.h"
#include "hilumi/dataset/hdf5_episode.h"
#include "hilumi/sim/episodes.h"
#include "hilumi/sim/renderer.h"
#include "hilumi/sim/scripted_operator.h"
#include "hilumi/sim/world.h"

namespace hilumi::stations {
namespace {

// Frames the operator stays after the cube is stacked before the scene ends.
constexpr int kFramesAfterSuccess = 10;

class SimSource final : public FrameSource {
 public:
  explicit SimSource(const SimSourceOptions& o) : options_(o) { NewScene(); }

  Result<CapturedFrame> Next() override {
    if (ended_) NewScene();
    CapturedFrame f;
    f.episode_start = first_;
    first_ = false;
    const sim::WorldState& s = world_.state();
    f.wrist = sim::EncodeJpeg(renderer_.RenderWrist(s), options_.jpeg_quality);
    f.third = sim::EncodeJpeg(renderer_.RenderThird(s), options_.jpeg_quality);
    f.pose = world_.Pose();
    const sim::Subtask before = world_.CurrentSubtask();
    HILUMI_RETURN_IF_ERROR(world_.Step(human_->NextAction(s)));
    // The operator marks a subtask done at the frame after which it is complete.
    f.subtask_done = static_cast<int>(world_.CurrentSubtask()) > static_cast<int>(before);
    if (world_.Success()) ++after_success_;
    if (after_success_ >= kFramesAfterSuccess ||
        world_.state().frame >= static_cast<int64_t>(options_.max_episode_frames)) {
      ended_ = true;
    }
    return f;
  }

  std::string Describe() const override {
    return "simulator (seed " + std::to_string(options_.seed) + ", ood share " +
           std::to_string(options_.ood_share) + ")";
  }

 private:
  void NewScene() {
    const uint64_t seed = sim::EpisodeSeed(options_.seed, scene_++, sim::SeedSalt::kEval);
    world_.Reset(seed, sim::DrawSceneSituations(seed, options_.ood_share));
    sim::OperatorOptions op;
    op.noise = options_.noise;
    op.skill = options_.skill;
    op.seed = seed;
    human_ = std::make_unique<sim::ScriptedOperator>(op);
    after_success_ = 0;
    ended_ = false;
    first_ = true;
  }

  SimSourceOptions options_;
  sim::World world_;
  sim::Renderer renderer_;
  std::unique_ptr<sim::ScriptedOperator> human_;
  uint64_t scene_ = 0;
  int after_success_ = 0;
  bool ended_ = false, first_ = true;
};

class ReplaySource final : public FrameSource {
 public:
  ReplaySource(std::string path, dataset::Episode e) : path_(std::move(path)), e_(std::move(e)) {}
  Result<CapturedFrame> Next() override {
    CapturedFrame f;
    f.episode_start = t_ == 0;
    f.wrist = e_.wrist[t_];
    f.third = e_.third[t_];
    f.pose = e_.qpos[t_];
    f.subtask_done = t_ + 1 == e_.size();
    t_ = (t_ + 1) % e_.size();
    return f;
  }
  std::string Describe() const override {
    return "replay of " + path_ + " (" + std::to_string(e_.size()) + " frames)";
  }

 private:
  std::string path_;
  dataset::Episode e_;
  size_t t_ = 0;
};

}  // namespace

Status ValidateSimSourceOptions(const SimSourceOptions& o) {
  if (!(o.ood_share >= 0 && o.ood_share <= 1)) {
    return InvalidArgumentError("sim ood_share must be in [0, 1]");
  }
  sim::OperatorOptions op;
  op.noise = o.noise;
  op.skill = o.skill;
  HILUMI_RETURN_IF_ERROR(sim::ValidateOperatorOptions(op));
  if (o.jpeg_quality < 1 || o.jpeg_quality > 100) {
    return InvalidArgumentError("sim jpeg_quality must be 1..100");
  }
  if (o.max_episode_frames < 30)
    return InvalidArgumentError("sim max_episode_frames must be >= 30");
  return Status::Ok();
}

Result<std::unique_ptr<FrameSource>> MakeSimSource(const SimSourceOptions& options) {
  HILUMI_RETURN_IF_ERROR(ValidateSimSourceOptions(options));
  return std::unique_ptr<FrameSource>(new SimSource(options));
}

Result<std::unique_ptr<FrameSource>> MakeReplaySource(const std::string& path) {
  HILUMI_ASSIGN_OR_RETURN(dataset::Episode e, dataset::ReadEpisodeFile(path));
  if (e.size() < 2) return InvalidArgumentError(path + ": a replay needs at least 2 frames");
  return std::unique_ptr<FrameSource>(new ReplaySource(path, std::move(e)));
}

}  // namespace hilumi::stations

// --- Cameras + UDP tracker ------------------------------------------------------------------

namespace hilumi::stations {
namespace {

// Unix ns now (the clock the kernel stamps datagrams with: SO_TIMESTAMPNS).
int64_t RealNanos() {
  timespec ts{};
  ::clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

struct TimedPose {
  int64_t at_ns = 0;  // when the datagram arrived (kernel timestamp)
  dataset::PoseVector pose{};
};

// One camera, read on a thread of its own. VideoCapture::read blocks (a USB camera until
// its next frame, an RTSP stream for as long as the network stalls), and one tick thread
// serves every station of the process: it must never wait on a camera. The grabber keeps
// the newest frame, already resized and JPEG-encoded; Latest() hands it over at once. A
// camera that fails 30 reads in a row is opened again (after 1 s when it would not open).
// A file plays at its own frame rate (CAP_PROP_FPS, else 30), as a camera would deliver it.
// The thread's state is shared with it, so a read that never returns cannot hold up the
// station's stop: the destructor waits 2 s, then leaves the thread to end with the process.
class CameraGrabber {
 public:
  struct Frame {
    std::vector<uint8_t> jpeg;
    int64_t read_ns = 0;  // Unix ns when the read returned (0: no frame yet)
  };

  CameraGrabber(std::string name, int jpeg_quality)
      : state_(std::make_shared<State>(std::move(name), jpeg_quality)) {}
  ~CameraGrabber() {
    if (!thread_.joinable()) return;
    RequestStop();
    std::unique_lock<std::mutex> lock(state_->mu);
    if (state_->cv.wait_for(lock, std::chrono::seconds(2), [&] { return state_->exited; })) {
      lock.unlock();
      thread_.join();
    } else {
      thread_.detach();  // stuck in read(): it holds its own reference to the state
    }
  }
  CameraGrabber(const CameraGrabber&) = delete;
  CameraGrabber& operator=(const CameraGrabber&) = delete;

  // Opens the camera here (NOT_FOUND if it does not open), starts the thread, and waits up
  // to 2 s for a first frame so that a station's first frames are not all unusable.
  Status Start() {
    if (!Open(state_->cap, state_->name, &state_->period)) {
      return NotFoundError("camera '" + state_->name + "' does not open");
    }
    thread_ = std::thread([state = state_] { Run(*state); });
    std::unique_lock<std::mutex> lock(state_->mu);
    state_->cv.wait_for(lock, std::chrono::seconds(2), [&] { return state_->latest.read_ns > 0; });
    return Status::Ok();
  }

  // Tells the thread to stop without waiting (a source stops all its cameras first, then
  // waits for each, so a stuck camera costs one 2 s wait, not one per camera).
  void RequestStop() {
    std::lock_guard<std::mutex> lock(state_->mu);
    state_->stop = true;
    state_->cv.notify_all();
  }

  Frame Latest() const {
    std::lock_guard<std::mutex> lock(state_->mu);
    return state_->latest;
  }
  const std::string& name() const { return state_->name; }

  static bool Open(cv::VideoCapture& cap, const std::string& name,
                   std::chrono::nanoseconds* period) {
    // Opening and reading a network stream give up after these (FFmpeg backend); a device
    // or a file does not stall.
    const std::vector<int> timeouts = {cv::CAP_PROP_OPEN_TIMEOUT_MSEC, 5000,
                                       cv::CAP_PROP_READ_TIMEOUT_MSEC, 2000};
    const bool index = !name.empty() && name.find_first_not_of("0123456789") == std::string::npos;
    if (index) {
      int device = -1;
      const auto [end, ec] = std::from_chars(name.data(), name.data() + name.size(), device);
      if (ec != std::errc() || end != name.data() + name.size() || device > 4095) return false;
      return cap.open(device);
    }
    // A file name (not a URL) that is not there: no backend can open it, so do not let
    // each of them probe for it.
    const bool url = name.find("://") != std::string::npos;
    if (!url && !std::filesystem::exists(name)) return false;
    if (!(url ? cap.open(name, cv::CAP_ANY, timeouts) : cap.open(name))) return false;
    if (!url) {
      const double fps = cap.get(cv::CAP_PROP_FPS);
      *period = std::chrono::nanoseconds(
          static_cast<int64_t>(1e9 / (fps > 0 && fps <= 240 ? fps : 30.0)));
    }
    return true;
  }

 private:
  struct State {
    State(std::string n, int q) : name(std::move(n)), jpeg_quality(q) {}
    const std::string name;
    const int jpeg_quality;
    cv::VideoCapture cap;                // the thread's alone once it runs
    std::chrono::nanoseconds period{0};  // files: pace reads at this; 0 for live sources
    std::mutex mu;
    std::condition_variable cv;
    Frame latest;                       // guarded by mu
    bool stop = false, exited = false;  // guarded by mu
  };

  static void Run(State& s) {
    int misses = 0;
    auto next = std::chrono::steady_clock::now();
    // Waits until `t` or the stop, whichever comes first; false on the stop.
    auto wait_until = [&s](std::chrono::steady_clock::time_point t) {
      std::unique_lock<std::mutex> lock(s.mu);
      return !s.cv.wait_until(lock, t, [&s] { return s.stop; });
    };
    for (bool first = true;; first = false) {
      if (s.period.count() > 0 && !first) next += s.period;  // a file: at its frame rate
      if (!wait_until(s.period.count() > 0 ? next : std::chrono::steady_clock::now())) break;
      cv::Mat img;
      if (!s.cap.read(img) || img.empty()) {
        auto pause = std::chrono::steady_clock::now() + std::chrono::milliseconds(33);
        if (++misses >= 30) {
          misses = 0;
          s.cap.release();
          if (!Open(s.cap, s.name, &s.period)) pause += std::chrono::seconds(1);
        }
        if (!wait_until(pause)) break;
        next = std::chrono::steady_clock::now();
        continue;
      }
      misses = 0;
      const int64_t read_ns = RealNanos();
      cv::Mat small;
      cv::resize(img, small, cv::Size(sim::kImageSize, sim::kImageSize), 0, 0, cv::INTER_AREA);
      std::vector<uint8_t> jpeg = sim::EncodeJpeg(small, s.jpeg_quality);
      std::lock_guard<std::mutex> lock(s.mu);
      s.latest.jpeg = std::move(jpeg);
      s.latest.read_ns = read_ns;
      s.cv.notify_all();
    }
    std::lock_guard<std::mutex> lock(s.mu);
    s.exited = true;
    s.cv.notify_all();
  }

  std::shared_ptr<State> state_;
  std::thread thread_;
};

class CaptureSourceImpl final : public CaptureSource {
 public:
  CaptureSourceImpl(CaptureSourceOptions o, int fd, uint16_t port)
      : options_(std::move(o)),
        fd_(fd),
        port_(port),
        wrist_(options_.wrist_camera, options_.jpeg_quality),
        third_(options_.third_camera, options_.jpeg_quality) {}
  ~CaptureSourceImpl() override {
    wrist_.RequestStop();
    third_.RequestStop();
    if (fd_ >= 0) ::close(fd_);
  }

  Status OpenCameras() {
    HILUMI_RETURN_IF_ERROR(wrist_.Start());
    return third_.Start();
  }

  Result<CapturedFrame> Next() override {
    CapturedFrame f;
    std::string problem;
    const int64_t now = RealNanos();
    int64_t wrist_read_ns = 0;
    for (auto [grabber, out] : {std::pair{&wrist_, &f.wrist}, std::pair{&third_, &f.third}}) {
      CameraGrabber::Frame latest = grabber->Latest();
      const int64_t age_ms = (now - latest.read_ns) / 1000000;
      if (latest.read_ns == 0 || age_ms > static_cast<int64_t>(options_.max_frame_age_ms)) {
        if (problem.empty()) {
          problem = "camera '" + grabber->name() + "' gave no frame" +
                    (latest.read_ns == 0 ? std::string(" yet")
                                         : " for " + std::to_string(age_ms) + " ms");
        }
        continue;
      }
      *out = std::move(latest.jpeg);
      if (grabber == &wrist_) wrist_read_ns = latest.read_ns;
    }
    // The pose is matched to the moment the wrist camera's frame was read.
    const int64_t at = wrist_read_ns > 0 ? wrist_read_ns : now;
    Drain();
    if (poses_.empty()) {
      if (problem.empty()) problem = "tracker silent: no pose received yet";
    } else {
      const TimedPose* best = &poses_.front();
      for (const TimedPose& p : poses_) {
        if (std::llabs(p.at_ns - at) < std::llabs(best->at_ns - at)) best = &p;
      }
      f.pose = best->pose;
      const double age_ms = static_cast<double>(now - best->at_ns) * 1e-6;
      if (age_ms > options_.max_pose_age_ms && problem.empty()) {
        problem = "tracker silent for " + std::to_string(static_cast<int>(age_ms)) + " ms";
      }
    }
    f.subtask_done = done_;
    done_ = false;
    f.episode_start = first_;
    first_ = false;
    f.problem = problem;
    return f;
  }

  std::string Describe() const override {
    return "cameras " + options_.wrist_camera + " + " + options_.third_camera +
           ", tracker on udp " + options_.tracker_bind + ":" + std::to_string(port_);
  }
  uint16_t port() const override { return port_; }
  uint64_t bad_datagrams() const override { return bad_; }

 private:
  // Takes every datagram waiting on the socket.
  void Drain() {
    char buf[1025];
    alignas(cmsghdr) char control[CMSG_SPACE(sizeof(timespec))];
    while (true) {
      iovec iov{buf, sizeof buf};
      msghdr m{};
      m.msg_iov = &iov;
      m.msg_iovlen = 1;
      m.msg_control = control;
      m.msg_controllen = sizeof control;
      const ssize_t n = ::recvmsg(fd_, &m, MSG_DONTWAIT);
      if (n < 0) break;
      int64_t arrived = RealNanos();
      for (cmsghdr* c = CMSG_FIRSTHDR(&m); c != nullptr; c = CMSG_NXTHDR(&m, c)) {
        if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_TIMESTAMPNS) {
          timespec ts{};
          std::memcpy(&ts, CMSG_DATA(c), sizeof ts);
          arrived = static_cast<int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
        }
      }
      if (n == 0 || n > 1024) {
        ++bad_;
        continue;
      }
      auto pose = Parse(std::string_view(buf, static_cast<size_t>(n)));
      if (!pose.ok()) {
        ++bad_;
        continue;
      }
      poses_.push_back({arrived, *pose});
      if (poses_.size() > 32) poses_.pop_front();
    }
  }

  Result<dataset::PoseVector> Parse(std::string_view text) {
    auto j = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
    if (j.is_discarded() || !j.is_object()) return InvalidArgumentError("not a JSON object");
    try {
      const auto& p = j.at("p");
      const auto& q = j.at("q");
      if (!p.is_array() || p.size() != 3 || !q.is_array() || q.size() != 4) {
        return InvalidArgumentError("p needs 3 numbers, q 4");
      }
      dataset::PoseVector v{};
      for (int i = 0; i < 3; ++i) v[i] = p.at(i).get<float>();
      for (int i = 0; i < 4; ++i) v[3 + i] = q.at(i).get<float>();
      v[7] = j.at("g").get<float>();
      if (!dataset::PoseDefect(v).empty()) return InvalidArgumentError(dataset::PoseDefect(v));
      if (j.contains("done") && j.at("done").get<bool>()) done_ = true;
      return v;
    } catch (const nlohmann::json::exception& e) {
      return InvalidArgumentError(e.what());
    }
  }

  CaptureSourceOptions options_;
  int fd_ = -1;
  uint16_t port_ = 0;
  CameraGrabber wrist_, third_;
  std::deque<TimedPose> poses_;
  bool done_ = false, first_ = true;
  uint64_t bad_ = 0;
};

}  // namespace

Result<std::unique_ptr<CaptureSource>> CaptureSource::Create(const CaptureSourceOptions& o) {
  if (o.wrist_camera.empty() || o.third_camera.empty()) {
    return InvalidArgumentError("capture source: both wrist_camera and third_camera are needed");
  }
  if (o.jpeg_quality < 1 || o.jpeg_quality > 100) {
    return InvalidArgumentError("capture source: jpeg_quality must be 1..100");
  }
  if (o.max_frame_age_ms < 10 || o.max_pose_age_ms < 10) {
    return InvalidArgumentError(
        "capture source: max_frame_age_ms and max_pose_age_ms must be >= 10 (ms)");
  }
  const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return ErrnoStatus(errno, "tracker socket");
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(o.tracker_port);
  if (::inet_pton(AF_INET, o.tracker_bind.c_str(), &addr.sin_addr) != 1) {
    ::close(fd);
    return InvalidArgumentError("tracker_bind '" + o.tracker_bind + "' is not an IPv4 address");
  }
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    const int err = errno;
    ::close(fd);
    return ErrnoStatus(
        err, "bind the tracker port " + o.tracker_bind + ":" + std::to_string(o.tracker_port));
  }
  socklen_t len = sizeof addr;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  const int on = 1;
  ::setsockopt(fd, SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on);  // arrival times for the sync
  auto source = std::make_unique<CaptureSourceImpl>(o, fd, ntohs(addr.sin_port));
  HILUMI_RETURN_IF_ERROR(source->OpenCameras());
  return std::unique_ptr<CaptureSource>(std::move(source));
}

}  // namespace hilumi::stations
