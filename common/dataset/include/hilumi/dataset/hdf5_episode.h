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
//   root attributes: schema_version, task, site, station, operator, round, stream,
//   trigger_kind, trigger_score, trigger_threshold, trigger_frame, truncated, sim,
//   fps, qpos_layout, image_encoding, episode_id
//
// Readers also accept cameras stored raw as (T, H, W, 3) uint8 RGB (the other
// form the converter takes); ReadEpisodeFile re-encodes such frames as PNG so
// the in-memory Episode always holds encoded images, losslessly.
//
// Writes are atomic: the file is written as <name>.partial, flushed, fsync-ed
// and renamed, so a crash never leaves a half-written episode_*.hdf5.
// Files are byte-for-byte deterministic for the same Episode (HDF5 object
// time tracking is off).
// Threading: the Debian HDF5 library is not thread-safe; every call here takes
// one process-wide lock, so calls from several threads are safe but serial.
#ifndef HILUMI_DATASET_HDF5_EPISODE_H_
#define HILUMI_DATASET_HDF5_EPISODE_H_

#include <optional>
#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/dataset/episode.h"

namespace hilumi::dataset {

inline constexpr int64_t kSchemaVersion = 1;

// Writes `episode` to `path` (any name; datasets use EpisodeFileName()).
// Validates first; an invalid episode writes nothing.
Status WriteEpisodeFile(const std::string& path, const Episode& episode);

// Reads a whole episode; errors name the file and the missing or bad array.
Result<Episode> ReadEpisodeFile(const std::string& path);

// Reads only the attributes and the frame count (cheap: no images).
struct EpisodeHeader {
  EpisodeMeta meta;
  size_t frames = 0;
};
Result<EpisodeHeader> ReadEpisodeHeader(const std::string& path);

// Every defect of one file, each a line naming the array or attribute, e.g.
// "/timestamp: not strictly increasing at frame 17 (1.2 after 1.3)". Empty if
// the file is sound. Decodes every image.
std::vector<std::string> FindEpisodeDefects(const std::string& path);

// FindEpisodeDefects() and the header in one read of the file: `header` is set
// when the file's attributes and arrays are structurally sound (what
// ReadEpisodeHeader() would return), even if values are defective.
struct EpisodeInspection {
  std::optional<EpisodeHeader> header;
  std::vector<std::string> defects;
};
EpisodeInspection InspectEpisodeFile(const std::string& path);

}  // namespace hilumi::dataset

#endif  // HILUMI_DATASET_HDF5_EPISODE_H_
