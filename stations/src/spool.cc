#include "hilumi/stations/spool.h"

#include <fcntl.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>
#include <nlohmann/json.hpp>

#include "hilumi/base/json.h"
#include "hilumi/base/sha256.h"
#include "hilumi/dataset/hdf5_episode.h"
#include "hilumi/transport/crc32c.h"

namespace hilumi::stations {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr uint32_t kMagic = 0x31505348;  // "HSP1"
constexpr uint8_t kHeaderRecord = 1;
constexpr uint8_t kFrameRecord = 2;
constexpr uint8_t kTailRecord = 3;
constexpr size_t kRecordPrefix = 13;  // magic, length, crc, type
constexpr const char* kLog = "frames.log";
constexpr const char* kFile = "segment.hdf5";
constexpr const char* kSealed = "sealed.json";
constexpr const char* kAcked = "acked.json";
constexpr size_t kMaxHeaderBytes = 64 * 1024;
constexpr size_t kMaxSealedBytes = 256 * 1024;

void PutU32(std::string& out, uint32_t v) {
  for (int i = 0; i < 4; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}
void PutU64(std::string& out, uint64_t v) {
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}
void PutF64(std::string& out, double v) {
  uint64_t bits;
  std::memcpy(&bits, &v, 8);
  PutU64(out, bits);
}
void PutF32(std::string& out, float v) {
  uint32_t bits;
  std::memcpy(&bits, &v, 4);
  PutU32(out, bits);
}
void PutBytes(std::string& out, const std::vector<uint8_t>& b) {
  PutU32(out, static_cast<uint32_t>(b.size()));
  out.append(reinterpret_cast<const char*>(b.data()), b.size());
}

// Reads little-endian values from a byte view; any read past the end sets `bad`.
struct Cursor {
  std::string_view data;
  size_t pos = 0;
  bool bad = false;
  uint64_t Get(int bytes) {
    if (data.size() - pos < static_cast<size_t>(bytes)) {
      bad = true;
      return 0;
    }
    uint64_t v = 0;
    for (int i = 0; i < bytes; ++i) {
      v |= uint64_t{static_cast<uint8_t>(data[pos + i])} << (8 * i);
    }
    pos += bytes;
    return v;
  }
  double F64() {
    const uint64_t bits = Get(8);
    double v;
    std::memcpy(&v, &bits, 8);
    return v;
  }
  float F32() {
    const auto bits = static_cast<uint32_t>(Get(4));
    float v;
    std::memcpy(&v, &bits, 4);
    return v;
  }
  std::vector<uint8_t> Bytes() {
    const uint64_t n = Get(4);
    if (bad || data.size() - pos < n) {
      bad = true;
      return {};
    }
    std::vector<uint8_t> out(data.begin() + pos, data.begin() + pos + n);
    pos += n;
    return out;
  }
};

json TriggerJson(const dataset::TriggerRecord& t) {
  return {{"kind", t.kind},
          {"score", std::isfinite(t.score) ? json(t.score) : json(nullptr)},
          {"threshold", std::isfinite(t.threshold) ? json(t.threshold) : json(nullptr)},
          {"frame", t.frame}};
}

json HeaderJson(const SegmentHeader& h) {
  return {{"segment_id", h.segment_id},
          {"episode_id", h.episode_id},
          {"lease_id", h.lease_id},
          {"site", h.site},
          {"station", h.station},
          {"operator_id", h.operator_id},
          {"task", h.task},
          {"prompt", h.prompt},
          {"round", h.round},
          {"stream", std::string(dataset::EpisodeStreamName(h.stream))},
          {"trigger", TriggerJson(h.trigger)},
          {"start_frame", h.start_frame},
          {"start_ns", h.start_ns},
          {"simulated", h.simulated}};
}

double NumberOrNan(const json& j) {
  return j.is_number() ? j.get<double>() : std::numeric_limits<double>::quiet_NaN();
}

Result<SegmentHeader> HeaderFromJson(const json& j) {
  try {
    SegmentHeader h;
    h.segment_id = j.at("segment_id").get<std::string>();
    h.episode_id = j.at("episode_id").get<std::string>();
    h.lease_id = j.at("lease_id").get<std::string>();
    h.site = j.at("site").get<std::string>();
    h.station = j.at("station").get<std::string>();
    h.operator_id = j.at("operator_id").get<std::string>();
    h.task = j.at("task").get<std::string>();
    h.prompt = j.at("prompt").get<std::string>();
    h.round = j.at("round").get<uint32_t>();
    HILUMI_ASSIGN_OR_RETURN(h.stream,
                            dataset::ParseEpisodeStream(j.at("stream").get<std::string>()));
    const json& t = j.at("trigger");
    h.trigger.kind = t.at("kind").get<std::string>();
    h.trigger.score = NumberOrNan(t.at("score"));
    h.trigger.threshold = NumberOrNan(t.at("threshold"));
    h.trigger.frame = t.at("frame").get<int64_t>();
    h.start_frame = j.at("start_frame").get<uint64_t>();
    h.start_ns = j.at("start_ns").get<int64_t>();
    h.simulated = j.at("simulated").get<bool>();
    return h;
  } catch (const json::exception& e) {
    return DataLossError(std::string("segment header: ") + e.what());
  }
}

Status SyncDir(const std::string& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return ErrnoStatus(errno, "open " + dir);
  const int rc = ::fsync(fd);
  const int err = errno;
  ::close(fd);
  return rc == 0 ? Status::Ok() : ErrnoStatus(err, "fsync " + dir);
}

Result<uint64_t> FreeBytesOf(const std::string& dir) {
  struct statvfs s {};
  if (::statvfs(dir.c_str(), &s) != 0) return ErrnoStatus(errno, "statvfs " + dir);
  return static_cast<uint64_t>(s.f_bavail) * s.f_frsize;
}

std::string FramePayload(const SpoolFrame& f) {
  std::string out;
  out.reserve(96 + f.wrist.size() + f.third.size());
  PutU64(out, static_cast<uint64_t>(f.frame_id));
  PutF64(out, f.timestamp);
  for (float v : f.qpos) PutF32(out, v);
  for (float v : f.action) PutF32(out, v);
  PutBytes(out, f.wrist);
  PutBytes(out, f.third);
  return out;
}

Result<SpoolFrame> ParseFrame(std::string_view payload) {
  Cursor c{payload};
  SpoolFrame f;
  f.frame_id = static_cast<int64_t>(c.Get(8));
  f.timestamp = c.F64();
  for (float& v : f.qpos) v = c.F32();
  for (float& v : f.action) v = c.F32();
  f.wrist = c.Bytes();
  f.third = c.Bytes();
  if (c.bad || c.pos != payload.size()) return DataLossError("frame record of the wrong size");
  return f;
}

dataset::Episode EpisodeOf(const SegmentHeader& h, std::vector<SpoolFrame>& frames,
                           std::vector<dataset::PoseVector> tail, bool truncated) {
  dataset::Episode e;
  e.meta.episode_id = h.episode_id;
  e.meta.task = h.task;
  e.meta.site = h.site;
  e.meta.station = h.station;
  e.meta.operator_id = h.operator_id;
  e.meta.round = h.round;
  e.meta.stream = h.stream;
  e.meta.trigger = h.trigger;
  e.meta.truncated = truncated;
  e.meta.simulated = h.simulated;
  for (SpoolFrame& f : frames) {
    e.qpos.push_back(f.qpos);
    e.action.push_back(f.action);
    e.timestamp.push_back(f.timestamp);
    e.frame_id.push_back(f.frame_id);
    e.wrist.push_back(std::move(f.wrist));
    e.third.push_back(std::move(f.third));
  }
  e.action_tail = std::move(tail);
  return e;
}

json SealedJson(const SealedSegment& s) {
  return {{"header", HeaderJson(s.header)},
          {"frames", s.frames},
          {"tail_actions", s.tail_actions},
          {"truncated", s.truncated},
          {"recovered", s.recovered},
          {"bytes", s.bytes},
          {"sha256", s.sha256},
          {"end_ns", s.end_ns}};
}

Result<SealedSegment> ReadSealed(const std::string& dir) {
  HILUMI_ASSIGN_OR_RETURN(std::string text, ReadFileBytes(dir + "/" + kSealed, kMaxSealedBytes));
  HILUMI_ASSIGN_OR_RETURN(json j, ParseJson(text, dir + "/" + kSealed));
  SealedSegment s;
  try {
    HILUMI_ASSIGN_OR_RETURN(s.header, HeaderFromJson(j.at("header")));
    s.frames = j.at("frames").get<uint32_t>();
    s.tail_actions = j.value("tail_actions", uint32_t{0});  // absent before the action tail
    s.truncated = j.at("truncated").get<bool>();
    s.recovered = j.at("recovered").get<bool>();
    s.bytes = j.at("bytes").get<uint64_t>();
    s.sha256 = j.at("sha256").get<std::string>();
    s.end_ns = j.at("end_ns").get<int64_t>();
  } catch (const json::exception& e) {
    return DataLossError(dir + "/" + kSealed + ": " + e.what());
  }
  s.dir = dir;
  s.file = dir + "/" + kFile;
  return s;
}

// Writes segment.hdf5 and sealed.json from the log's whole frames.
Result<SealedSegment> SealDir(const std::string& dir, bool truncated, bool recovered) {
  SegmentHeader header;
  std::vector<dataset::PoseVector> tail;
  HILUMI_ASSIGN_OR_RETURN(std::vector<SpoolFrame> frames,
                          Spool::ReadFrames(dir, &header, nullptr, &tail));
  if (frames.empty()) return FailedPreconditionError(dir + ": no whole frame to seal");
  SealedSegment s;
  s.header = header;
  s.dir = dir;
  s.file = dir + "/" + kFile;
  s.frames = static_cast<uint32_t>(frames.size());
  s.tail_actions = static_cast<uint32_t>(tail.size());
  s.truncated = truncated;
  s.recovered = recovered;
  s.end_ns = static_cast<int64_t>(frames.back().timestamp * 1e9);
  const dataset::Episode episode = EpisodeOf(header, frames, std::move(tail), truncated);
  // Atomic and durable; a write that fails (a full disk) removes what it had written.
  HILUMI_RETURN_IF_ERROR(dataset::WriteEpisodeFile(s.file, episode));
  HILUMI_ASSIGN_OR_RETURN(s.sha256, Sha256File(s.file));
  std::error_code ec;
  s.bytes = fs::file_size(s.file, ec);
  if (ec) return UnavailableError("size of " + s.file + ": " + ec.message());
  HILUMI_RETURN_IF_ERROR(WriteFileAtomically(dir + "/" + kSealed, SealedJson(s).dump(2) + "\n"));
  return s;
}

}  // namespace

Result<FsyncPolicy> ParseFsyncPolicy(const std::string& name) {
  if (name == "every-frame") return FsyncPolicy::kEveryFrame;
  if (name == "interval") return FsyncPolicy::kInterval;
  if (name == "never") return FsyncPolicy::kNever;
  return InvalidArgumentError("fsync policy '" + name +
                              "': expected every-frame, interval or never");
}

std::string FsyncPolicyName(FsyncPolicy policy) {
  switch (policy) {
    case FsyncPolicy::kEveryFrame:
      return "every-frame";
    case FsyncPolicy::kInterval:
      return "interval";
    case FsyncPolicy::kNever:
      return "never";
  }
  return "?";
}

// --- SpoolWriter -------------------------------------------------------------------------

SpoolWriter::SpoolWriter(SpoolOptions options, SegmentHeader header, std::string dir, int fd)
    : options_(std::move(options)),
      header_(std::move(header)),
      dir_(std::move(dir)),
      fd_(fd),
      last_sync_(std::chrono::steady_clock::now()) {}

SpoolWriter::~SpoolWriter() {
  if (fd_ >= 0) ::close(fd_);
}

Status SpoolWriter::WriteRecord(uint8_t type, const std::string& payload, bool sync) {
  if (broken_ || fd_ < 0) {
    return FailedPreconditionError(dir_ + ": the segment's log is closed after an earlier error");
  }
  std::string record;
  record.reserve(kRecordPrefix + payload.size());
  PutU32(record, kMagic);
  PutU32(record, static_cast<uint32_t>(payload.size()));
  uint32_t crc = transport::Crc32c({&type, 1});
  crc = transport::Crc32c({reinterpret_cast<const uint8_t*>(payload.data()), payload.size()}, crc);
  PutU32(record, crc);
  record.push_back(static_cast<char>(type));
  record += payload;
  size_t done = 0;
  while (done < record.size()) {
    const ssize_t n = ::pwrite(fd_, record.data() + done, record.size() - done,
                               static_cast<off_t>(offset_ + done));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int err = n < 0 ? errno : ENOSPC;
      broken_ = true;
      // Cut what was written of this record, so the log ends at its last whole frame.
      if (::ftruncate(fd_, static_cast<off_t>(offset_)) == 0) ::fdatasync(fd_);
      Status s = ErrnoStatus(err, "append to " + dir_ + "/" + kLog);
      return err == ENOSPC || err == EDQUOT ? ResourceExhaustedError(s.message()) : s;
    }
    done += static_cast<size_t>(n);
  }
  offset_ += record.size();
  if (sync) {
    if (::fdatasync(fd_) != 0) {
      broken_ = true;
      return ErrnoStatus(errno, "fdatasync " + dir_ + "/" + kLog);
    }
    last_sync_ = std::chrono::steady_clock::now();
  }
  return Status::Ok();
}

Status SpoolWriter::Append(const SpoolFrame& frame) {
  for (const auto* pose : {&frame.qpos, &frame.action}) {
    const std::string defect = dataset::PoseDefect(*pose);
    if (!defect.empty()) {
      return InvalidArgumentError("frame " + std::to_string(frame.frame_id) + " not recorded: " +
                                  (pose == &frame.qpos ? "pose " : "action ") + defect);
    }
  }
  if (frame.wrist.empty() || frame.third.empty()) {
    return InvalidArgumentError("frame " + std::to_string(frame.frame_id) +
                                " not recorded: a camera image is empty");
  }
  if (!std::isfinite(frame.timestamp)) {
    return InvalidArgumentError("frame " + std::to_string(frame.frame_id) +
                                " not recorded: its timestamp is not finite");
  }
  const std::string payload = FramePayload(frame);
  if (payload.size() > options_.max_frame_bytes) {
    return InvalidArgumentError("frame " + std::to_string(frame.frame_id) + " is " +
                                std::to_string(payload.size()) + " bytes, more than the " +
                                std::to_string(options_.max_frame_bytes) + " a spool frame may be");
  }
  HILUMI_ASSIGN_OR_RETURN(uint64_t free, FreeBytesOf(dir_));
  if (free < options_.min_free_bytes / 2 + payload.size()) {
    return ResourceExhaustedError("spool disk nearly full: " + std::to_string(free >> 20) +
                                  " MiB free at " + dir_);
  }
  if (tail_actions_ > 0) {
    return FailedPreconditionError("frame " + std::to_string(frame.frame_id) +
                                   " not recorded: the segment's action tail has begun");
  }
  HILUMI_RETURN_IF_ERROR(WriteRecord(kFrameRecord, payload, SyncDue()));
  ++frames_;
  return Status::Ok();
}

bool SpoolWriter::SyncDue() const {
  if (options_.fsync == FsyncPolicy::kEveryFrame) return true;
  if (options_.fsync == FsyncPolicy::kNever) return false;
  return std::chrono::steady_clock::now() - last_sync_ >=
         std::chrono::milliseconds(options_.fsync_interval_ms);
}

Status SpoolWriter::AppendTailAction(const dataset::PoseVector& action) {
  if (frames_ == 0) return FailedPreconditionError("an action tail needs a frame before it");
  if (tail_actions_ >= dataset::kMaxActionTail) {
    return ResourceExhaustedError("the action tail is full (" +
                                  std::to_string(dataset::kMaxActionTail) + " actions)");
  }
  const std::string defect = dataset::PoseDefect(action);
  if (!defect.empty()) return InvalidArgumentError("tail action not recorded: " + defect);
  std::string payload;
  payload.reserve(4 * dataset::kPoseSize);
  for (float v : action) PutF32(payload, v);
  HILUMI_RETURN_IF_ERROR(WriteRecord(kTailRecord, payload, SyncDue()));
  ++tail_actions_;
  return Status::Ok();
}

Result<SealedSegment> SpoolWriter::Seal(bool truncated) {
  if (fd_ < 0) return FailedPreconditionError(dir_ + ": already sealed");
  if (::fdatasync(fd_) != 0 && !broken_) return ErrnoStatus(errno, "fdatasync " + dir_);
  ::close(fd_);
  fd_ = -1;
  return SealDir(dir_, truncated, /*recovered=*/false);
}

// --- Spool -------------------------------------------------------------------------------

Result<std::unique_ptr<Spool>> Spool::Open(SpoolOptions options) {
  if (options.dir.empty()) return InvalidArgumentError("spool: no directory given");
  if (options.fsync_interval_ms == 0 && options.fsync == FsyncPolicy::kInterval) {
    return InvalidArgumentError("spool: fsync_interval_ms must be > 0 with the interval policy");
  }
  std::error_code ec;
  fs::create_directories(options.dir, ec);
  if (ec) return UnavailableError("spool: cannot create " + options.dir + ": " + ec.message());
  HILUMI_ASSIGN_OR_RETURN(FileLock lock, FileLock::Acquire(options.dir + "/spool.lock"));
  return std::unique_ptr<Spool>(new Spool(std::move(options), std::move(lock)));
}

Result<uint64_t> Spool::FreeBytes() const { return FreeBytesOf(options_.dir); }

Result<std::vector<SpoolFrame>> Spool::ReadFrames(const std::string& segment_dir,
                                                  SegmentHeader* header, uint64_t* whole_bytes,
                                                  std::vector<dataset::PoseVector>* tail) {
  const std::string path = segment_dir + "/" + kLog;
  std::error_code ec;
  const uint64_t size = fs::file_size(path, ec);
  if (ec) return NotFoundError(path + ": " + ec.message());
  // A log holds at most what a segment of max_frames frames needs; bound the read anyway.
  HILUMI_ASSIGN_OR_RETURN(std::string bytes, ReadFileBytes(path, size + 1));
  std::vector<SpoolFrame> frames;
  std::vector<dataset::PoseVector> tail_actions;
  bool have_header = false;
  size_t pos = 0;
  while (bytes.size() - pos >= kRecordPrefix) {
    Cursor c{bytes, pos};
    const uint64_t magic = c.Get(4);
    const uint64_t length = c.Get(4);
    const auto crc = static_cast<uint32_t>(c.Get(4));
    const auto type = static_cast<uint8_t>(c.Get(1));
    if (magic != kMagic || bytes.size() - c.pos < length) break;
    const std::string_view payload(bytes.data() + c.pos, length);
    uint32_t want = transport::Crc32c({&type, 1});
    want =
        transport::Crc32c({reinterpret_cast<const uint8_t*>(payload.data()), payload.size()}, want);
    if (want != crc) break;
    if (type == kHeaderRecord && !have_header && pos == 0) {
      if (length > kMaxHeaderBytes) break;
      HILUMI_ASSIGN_OR_RETURN(json j, ParseJson(payload, path + " header"));
      HILUMI_ASSIGN_OR_RETURN(SegmentHeader h, HeaderFromJson(j));
      if (header != nullptr) *header = std::move(h);
      have_header = true;
    } else if (type == kFrameRecord && have_header && tail_actions.empty()) {
      auto f = ParseFrame(payload);
      if (!f.ok()) break;
      frames.push_back(std::move(*f));
    } else if (type == kTailRecord && !frames.empty() &&
               length == 4 * static_cast<uint64_t>(dataset::kPoseSize) &&
               tail_actions.size() < dataset::kMaxActionTail) {
      Cursor a{payload};
      dataset::PoseVector v;
      for (float& x : v) x = a.F32();
      tail_actions.push_back(v);
    } else {
      break;
    }
    pos = c.pos + length;
  }
  if (!have_header) return DataLossError(path + ": no whole header record");
  if (whole_bytes != nullptr) *whole_bytes = pos;
  if (tail != nullptr) *tail = std::move(tail_actions);
  return frames;
}

Result<Recovery> Spool::Recover() {
  Recovery out;
  std::error_code ec;
  std::vector<std::string> dirs;
  for (const auto& entry : fs::directory_iterator(options_.dir, ec)) {
    const std::string name = entry.path().filename().string();
    if (entry.is_directory() && name != "acked" && name != "rejected") {
      dirs.push_back(entry.path().string());
    }
  }
  if (ec) return UnavailableError("spool: cannot list " + options_.dir + ": " + ec.message());
  std::sort(dirs.begin(), dirs.end());
  for (const std::string& dir : dirs) {
    if (fs::exists(dir + "/" + kAcked)) {
      // Acknowledged, removal cut short: finish it.
      if (options_.keep_acked) {
        fs::create_directories(options_.dir + "/acked", ec);
        fs::rename(dir, options_.dir + "/acked/" + fs::path(dir).filename().string(), ec);
      } else {
        fs::remove_all(dir, ec);
      }
      continue;
    }
    if (fs::exists(dir + "/" + kSealed)) {
      auto s = ReadSealed(dir);
      if (s.ok()) {
        out.ready.push_back(std::move(*s));
        continue;
      }
      // A torn sealed.json cannot be: it is written atomically. Re-seal from the log.
    }
    SegmentHeader header;
    uint64_t whole = 0;
    auto frames = ReadFrames(dir, &header, &whole);
    if (!frames.ok()) {
      out.problems.push_back(dir + ": " + frames.status().message());
      continue;
    }
    const uint64_t size = fs::file_size(dir + "/" + kLog, ec);
    if (!ec && size > whole) {
      out.torn_bytes += size - whole;
      fs::resize_file(dir + "/" + kLog, whole, ec);
      if (ec) {
        out.problems.push_back(dir + ": cannot cut the torn tail: " + ec.message());
        continue;
      }
    }
    if (frames->size() < 2) {  // a segment needs 2 frames (progress targets)
      out.discarded.push_back(header);
      fs::remove_all(dir, ec);
      continue;
    }
    auto sealed = SealDir(dir, /*truncated=*/true, /*recovered=*/true);
    if (!sealed.ok()) {
      out.problems.push_back(dir + ": " + sealed.status().message());
      continue;
    }
    out.ready.push_back(std::move(*sealed));
  }
  if (!out.discarded.empty()) (void)SyncDir(options_.dir);
  return out;
}

Result<SealedSegment> Spool::Reseal(const std::string& segment_dir, bool truncated) {
  // A seal that failed after sealed.json was in place (e.g. the directory sync) is done.
  if (fs::exists(segment_dir + "/" + kSealed)) {
    auto done = ReadSealed(segment_dir);
    if (done.ok()) return done;
  }
  return SealDir(segment_dir, truncated, /*recovered=*/false);
}

Result<std::unique_ptr<SpoolWriter>> Spool::Begin(const SegmentHeader& header) {
  HILUMI_RETURN_IF_ERROR(dataset::ValidateEpisodeId(header.episode_id));
  HILUMI_ASSIGN_OR_RETURN(uint64_t free, FreeBytes());
  if (free < options_.min_free_bytes) {
    return ResourceExhaustedError(
        "spool disk full: " + std::to_string(free >> 20) + " MiB free at " + options_.dir + ", " +
        std::to_string(options_.min_free_bytes >> 20) + " MiB needed to start a segment");
  }
  const std::string dir = options_.dir + "/" + header.episode_id;
  std::error_code ec;
  if (!fs::create_directory(dir, ec)) {
    if (ec) return UnavailableError("spool: cannot create " + dir + ": " + ec.message());
    return AlreadyExistsError("spool: segment " + header.episode_id + " is already in the spool");
  }
  const std::string path = dir + "/" + kLog;
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) return ErrnoStatus(errno, "create " + path);
  std::unique_ptr<SpoolWriter> w(new SpoolWriter(options_, header, dir, fd));
  HILUMI_RETURN_IF_ERROR(w->WriteRecord(kHeaderRecord, HeaderJson(header).dump(), true));
  HILUMI_RETURN_IF_ERROR(SyncDir(options_.dir));
  return w;
}

Status Spool::Remove(const SealedSegment& segment, const std::string& ack_json) {
  HILUMI_RETURN_IF_ERROR(WriteFileAtomically(segment.dir + "/" + kAcked, ack_json));
  std::error_code ec;
  if (options_.keep_acked) {
    fs::create_directories(options_.dir + "/acked", ec);
    const std::string dest = options_.dir + "/acked/" + fs::path(segment.dir).filename().string();
    fs::rename(segment.dir, dest, ec);
    if (ec) return UnavailableError("spool: cannot move " + segment.dir + ": " + ec.message());
    return SyncDir(options_.dir);
  }
  for (const char* name : {kLog, kFile, kSealed}) fs::remove(segment.dir + "/" + name, ec);
  fs::remove_all(segment.dir, ec);
  if (ec) return UnavailableError("spool: cannot remove " + segment.dir + ": " + ec.message());
  return SyncDir(options_.dir);
}

Result<std::string> Spool::Reject(const SealedSegment& segment, const std::string& reason) {
  std::error_code ec;
  fs::create_directories(options_.dir + "/rejected", ec);
  if (ec) return UnavailableError("spool: cannot create rejected/: " + ec.message());
  HILUMI_RETURN_IF_ERROR(WriteFileAtomically(segment.dir + "/rejected.txt", reason + "\n"));
  const std::string dest = options_.dir + "/rejected/" + fs::path(segment.dir).filename().string();
  fs::rename(segment.dir, dest, ec);
  if (ec) return UnavailableError("spool: cannot move " + segment.dir + ": " + ec.message());
  HILUMI_RETURN_IF_ERROR(SyncDir(options_.dir));
  return dest;
}

}  // namespace hilumi::stations
