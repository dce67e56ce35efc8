// HDF5 episode files in the ALOHA layout that openpi's
// examples/aloha_real/convert_aloha_data_to_lerobot.py reads.
//
//   /observations/qpos             (T, 8) float32   px,py,pz,qw,qx,qy,qz,gripper
//   /observations/images/wrist     (T, S) uint8     one JPEG per row, zero-padded to S
//   /observations/images/third     (T, S) uint8
//   /observations/image_sizes/wrist, /third  (T,) uint32  JPEG byte count per frame
//   /action                        (T, 8) float32   the human's next pose + gripper
//   /timestamp                     (T,) float64     seconds since the Unix epoch
//   /frame_id                      (T,) int64       station stream frame id
//   /action_tail                   (M, 8) float32   optional: the actions after the last
//                                                   frame's (episode.h), only when M > 0
//   root attributes: schema_version, task, site, station, operator, round, stream,
//   trigger_kind, trigger_score, trigger_threshold, trigger_frame, truncated, sim,
//   fps, qpos_layout, image_encoding, episode_id
//
// Readers also accept cameras stored raw as (T, H, W, 3) uint8 RGB (the other
// form the converter takes); ReadEpisodeFile re-encodes such frames as PNG so
// the in-memory Episode always holds encoded images, losslessly.
//
// Reading: every reader has a path form, which reads the whole file once (at
// most kMaxEpisodeFileBytes), and a bytes form for a file already in memory,
// so a caller can hash and parse the very same bytes (a file that changes on
// disk between a hash and a second read can never be mistaken for the one
// hashed). HDF5 parses the bytes through its in-memory core driver, in a
// child process (the program hilumi-episode-reader): libhdf5 1.10 itself overflows buffers on some
// corrupt files (found by tests/fuzz), so a crash or hang there must not take hilumi with it; it
// becomes a defect of the file ("HDF5 crashed reading it ..."). Readers bound what a file may
// claim: at most kMaxEpisodeFrames frames, frames of at most kMaxImageBytes (encoded) or
// kMaxImageSide pixels a side (raw), and no array may claim more bytes than the file stores (or,
// compressed, than deflate can expand to).
//
// Writes are atomic: the file is written as <name>.partial, flushed, fsync-ed
// and renamed, so a crash never leaves a half-written episode_*.hdf5.
// Files are byte-for-byte deterministic for the same Episode (HDF5 object
// time tracking is off).
// Threading: the Debian HDF5 library is not thread-safe; every call here takes
// one process-wide lock (readers hold it only while they fork), so calls from
// several threads are safe. The reader's child runs nothing but HDF5 and the
// serialisation of its answer, so forking from a multi-threaded process is
// safe as long as other threads do not hold the HDF5 lock (they cannot: it is
// private). While a call runs, HDF5's automatic error printing is off (errors
// become Status); the process's own setting is restored when it returns.
#ifndef HILUMI_DATASET_HDF5_EPISODE_H_
#define HILUMI_DATASET_HDF5_EPISODE_H_

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/dataset/episode.h"

namespace hilumi::dataset {

inline constexpr int64_t kSchemaVersion = 1;
// An episode file larger than this is refused (a 30 s demo of two 224x224 JPEG views is ~30 MB).
inline constexpr size_t kMaxEpisodeFileBytes = size_t{1} << 30;
// At most this many frames per episode (about 55 minutes at 30 Hz).
inline constexpr size_t kMaxEpisodeFrames = 100000;

// Writes `episode` to `path` (any name; datasets use EpisodeFileName()), atomically and
// durably: the file is built in memory and written with WriteFileAtomically, so a failure
// (e.g. a full disk) leaves neither the file nor a partial one. Validates first; an invalid
// episode writes nothing. Holds the whole file in memory while writing it.
Status WriteEpisodeFile(const std::string& path, const Episode& episode);

// Testing seam for the child process that parses files. Thread-safe: each read takes a copy of
// the hooks set at its start.
//
// By default the child is the program hilumi-episode-reader, started with posix_spawn (no
// fork of this process, so any number of threads may read at once): HILUMI_EPISODE_READER
// names it if set, else the one next to the running executable, else the one this build made.
struct IsolatedReaderHooks {
  int deadline_ms = 60000;  // a child that takes longer is killed; the file is a defect
  // Run this program (and leading arguments) as the child instead (tests: one that crashes).
  std::vector<std::string> reader_command;
  // Fork this process instead of starting a program, and call the two hooks in the child
  // (tests/fuzz collects the child's coverage and sanitizer reports this way). Only for a
  // process with one thread: a child forked from several may deadlock on a lock another
  // thread held (GCC 12's ASan allocator does not guard against that).
  bool fork_child = false;
  void (*child_start)() = nullptr;  // in the forked child, first thing (stderr is /dev/null)
  void (*child_exit)() = nullptr;   // in the forked child, after it has sent its answer
};
void SetIsolatedReaderHooks(const IsolatedReaderHooks& hooks);

// Reads a whole episode; errors name the file and the missing or bad array
// (DATA_LOSS for a defective file; UNAVAILABLE when the HDF5 reader process
// could not run, which is not the file's fault).
Result<Episode> ReadEpisodeFile(const std::string& path);
// The same from the file's bytes; `name` labels errors.
Result<Episode> ParseEpisode(std::string_view bytes, const std::string& name);

// Reads only the attributes and the frame count (cheap: no images).
struct EpisodeHeader {
  EpisodeMeta meta;
  size_t frames = 0;
};
Result<EpisodeHeader> ReadEpisodeHeader(const std::string& path);
Result<EpisodeHeader> ParseEpisodeHeader(std::string_view bytes, const std::string& name);

// Every defect of one file, each a line naming the array or attribute, e.g.
// "/timestamp[17]: not strictly increasing (1.2 after 1.3)". Empty if the file
// is sound. Decodes every image (see image.h: corrupt JPEG data is a defect).
std::vector<std::string> FindEpisodeDefects(const std::string& path);

// FindEpisodeDefects() and the header in one read of the file: `header` is set
// when the file's attributes and arrays are structurally sound (what
// ReadEpisodeHeader() would return), even if values are defective.
// `reader_failed`: the file could not be read (an I/O or resource error, not
// a missing or oversized file), or the HDF5 reader process could not be
// started or could not read its input (defects[0] says why); that is not a
// defect of the file, and inspecting it again later may succeed.
struct EpisodeInspection {
  std::optional<EpisodeHeader> header;
  std::vector<std::string> defects;
  bool reader_failed = false;
};
EpisodeInspection InspectEpisodeFile(const std::string& path);
EpisodeInspection InspectEpisode(std::string_view bytes);

}  // namespace hilumi::dataset

#endif  // HILUMI_DATASET_HDF5_EPISODE_H_
