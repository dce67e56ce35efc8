// The station's local spool: every recorded frame is written here before anything else
// happens to it, so that no network fault and no crash of the station loses it.
//
// Layout under the spool directory (one directory per segment, named by its episode id):
//   spool.lock                   flock(2) held by the one station process using the spool
//   <episode id>/frames.log      append-only records (below)
//   <episode id>/segment.hdf5    the sealed episode file (docs/dataset-format.md)
//   <episode id>/sealed.json     written last, atomically: the header, frame count,
//                                truncated flag, byte size and SHA-256 of segment.hdf5
//   <episode id>/acked.json      the coordinator's acknowledgement, just before removal
//   rejected/<episode id>/       segments the coordinator refused: kept, never uploaded again
//   acked/<episode id>/          acknowledged segments, only with keep_acked
//
// frames.log record: u32 magic "HSP1" (0x31505348 little-endian), u32 payload length,
// u32 CRC-32C of the type byte and the payload, u8 type, payload. Type 1 (first and only
// once) is the segment header as JSON; type 2 is one frame: i64 frame id, f64 timestamp
// (Unix s), 8 x f32 qpos, 8 x f32 action, u32 + bytes wrist image, u32 + bytes third image.
// Type 3 is one action of the segment's action tail (8 x f32, docs/dataset-format.md): only
// after the last frame; a frame record after one ends the log there.
// All integers and floats little-endian.
//
// Recovery (Spool::Recover, at start): a segment with sealed.json is ready to upload (again:
// uploads are idempotent by segment id). A segment without it was cut by a crash: its log is
// read up to the last record whose length and CRC are whole, the torn tail is cut off, and
// the frames before it are sealed as a truncated segment (the crash policy:
// docs/station.md). A cut segment with fewer than 2 whole frames is removed (listed in
// Recovery::discarded); its lease is left to expire at the coordinator.
//
// Durability: the header record and every seal are fdatasync-ed; frames are synced per
// `fsync` policy (every frame, at most every `fsync_interval_ms`, or never). A process
// crash loses nothing either way (the kernel holds written pages); the policy bounds what a
// power cut can take.
// Threading: a Spool and each SpoolWriter are used from one thread at a time.
#ifndef HILUMI_STATIONS_SPOOL_H_
#define HILUMI_STATIONS_SPOOL_H_

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "hilumi/base/file_util.h"
#include "hilumi/base/status.h"
#include "hilumi/dataset/episode.h"

namespace hilumi::stations {

enum class FsyncPolicy { kEveryFrame, kInterval, kNever };
Result<FsyncPolicy> ParseFsyncPolicy(const std::string& name);  // every-frame|interval|never
std::string FsyncPolicyName(FsyncPolicy policy);

struct SpoolOptions {
  std::string dir;  // created if missing
  FsyncPolicy fsync = FsyncPolicy::kInterval;
  uint32_t fsync_interval_ms = 200;
  // A segment is not started while the spool's file system has less free space than this,
  // and a frame is refused (RESOURCE_EXHAUSTED) once it would go below half of it.
  uint64_t min_free_bytes = uint64_t{64} << 20;
  uint64_t max_frame_bytes = uint64_t{16} << 20;  // one frame record, both images included
  // Acknowledged segments are moved to <dir>/acked/ instead of deleted (audits; the
  // operator prunes them). Off by default.
  bool keep_acked = false;
};

// What a segment is, known when its recording starts.
struct SegmentHeader {
  std::string segment_id;  // "<site>/<station>/<episode>/<start frame>" (coordination.idl)
  std::string episode_id;  // the file's episode id, also the spool directory's name
  std::string lease_id;
  std::string site;
  std::string station;  // the coordinator's station id, "<site>/<station>"
  std::string operator_id;
  std::string task;
  std::string prompt;
  uint32_t round = 0;
  dataset::EpisodeStream stream = dataset::EpisodeStream::kPolicy;
  dataset::TriggerRecord trigger;
  uint64_t start_frame = 0;  // frame index within the station's episode
  int64_t start_ns = 0;      // Unix ns
  bool simulated = false;
};

struct SpoolFrame {
  int64_t frame_id = 0;
  double timestamp = 0;  // Unix s
  dataset::PoseVector qpos{};
  dataset::PoseVector action{};
  std::vector<uint8_t> wrist, third;  // encoded images
};

// A segment sealed in the spool, waiting for its acknowledgement.
struct SealedSegment {
  SegmentHeader header;
  std::string dir;   // <spool>/<episode id>
  std::string file;  // dir + "/segment.hdf5"
  uint32_t frames = 0;
  uint32_t tail_actions = 0;  // actions of its action tail (not frames)
  bool truncated = false;     // stopped before the operator marked the subtask done
  bool recovered = false;     // sealed by Recover() after a crash cut it
  uint64_t bytes = 0;
  std::string sha256;
  int64_t end_ns = 0;
};

class SpoolWriter {
 public:
  ~SpoolWriter();
  SpoolWriter(const SpoolWriter&) = delete;
  SpoolWriter& operator=(const SpoolWriter&) = delete;

  // Appends one frame. Refuses (INVALID_ARGUMENT) a frame whose poses are unsound or whose
  // images are empty; RESOURCE_EXHAUSTED when the disk is (nearly) full; UNAVAILABLE or
  // DATA_LOSS when the write fails. After a failed write the segment's log ends at its last
  // whole frame (the torn bytes are cut off) and nothing more can be appended.
  Status Append(const SpoolFrame& frame);
  // Appends one action of the action tail: a pose the human took after the last frame's
  // action. Needs a frame first; after it, Append() refuses frames (FAILED_PRECONDITION).
  // At most dataset::kMaxActionTail. Synced per the fsync policy, as frames are.
  Status AppendTailAction(const dataset::PoseVector& action);
  // Seals: syncs the log, reads it back, writes segment.hdf5 from what it holds (so the
  // file is exactly what the spool recorded), then sealed.json. The writer is done after it.
  Result<SealedSegment> Seal(bool truncated);

  uint32_t frames() const { return frames_; }
  uint32_t tail_actions() const { return tail_actions_; }
  uint64_t bytes() const { return offset_; }
  const SegmentHeader& header() const { return header_; }
  const std::string& dir() const { return dir_; }

 private:
  friend class Spool;
  SpoolWriter(SpoolOptions options, SegmentHeader header, std::string dir, int fd);
  Status WriteRecord(uint8_t type, const std::string& payload, bool sync);
  bool SyncDue() const;

  SpoolOptions options_;
  SegmentHeader header_;
  std::string dir_;
  int fd_ = -1;
  uint64_t offset_ = 0;
  uint32_t frames_ = 0;
  uint32_t tail_actions_ = 0;
  bool broken_ = false;
  std::chrono::steady_clock::time_point last_sync_;
};

// What Recover() found.
struct Recovery {
  std::vector<SealedSegment> ready;  // sealed (before or now), to upload
  // Segments cut by a crash before their second whole frame: removed; their leases are to be given
  // back (lease id, round, station as recorded in the header).
  std::vector<SegmentHeader> discarded;
  uint64_t torn_bytes = 0;            // bytes cut off the ends of logs
  std::vector<std::string> problems;  // directories that could not be read (left in place)
};

class Spool {
 public:
  // Creates the directory if needed and takes its lock: a second station on the same
  // spool is refused (FAILED_PRECONDITION naming the holder's process id).
  static Result<std::unique_ptr<Spool>> Open(SpoolOptions options);

  // Seals what a crash left and lists every sealed segment (see the header comment).
  Result<Recovery> Recover();

  // Starts a segment: its directory and header record, synced. ALREADY_EXISTS if a
  // segment of that episode id is in the spool; RESOURCE_EXHAUSTED below min_free_bytes.
  Result<std::unique_ptr<SpoolWriter>> Begin(const SegmentHeader& header);

  // Seals, from its log, a segment whose SpoolWriter::Seal() failed (e.g. the disk filled
  // while segment.hdf5 was written; the frames are still in the log). A segment whose
  // sealed.json is already in place (the failure came after it) is returned as it is.
  Result<SealedSegment> Reseal(const std::string& segment_dir, bool truncated);

  // After the coordinator acknowledged the segment: writes acked.json first, then removes
  // the segment's directory (or moves it to acked/ with keep_acked); a crash in between
  // leaves acked.json, and Recover() finishes the job without uploading again.
  Status Remove(const SealedSegment& segment, const std::string& ack_json);

  // Moves a segment the coordinator refused to rejected/ (kept for the operator).
  Result<std::string> Reject(const SealedSegment& segment, const std::string& reason);

  // Every whole frame in a segment's log, in order (audits, tests, Seal), and, if `tail` is
  // given, the whole tail actions after them.
  static Result<std::vector<SpoolFrame>> ReadFrames(
      const std::string& segment_dir, SegmentHeader* header = nullptr,
      uint64_t* whole_bytes = nullptr, std::vector<dataset::PoseVector>* tail = nullptr);

  // Free bytes on the spool's file system.
  Result<uint64_t> FreeBytes() const;
  const SpoolOptions& options() const { return options_; }

 private:
  Spool(SpoolOptions options, FileLock lock)
      : options_(std::move(options)), lock_(std::move(lock)) {}
  SpoolOptions options_;
  FileLock lock_;
};

}  // namespace hilumi::stations

#endif  // HILUMI_STATIONS_SPOOL_H_
