// Dataset directories and their manifest.
//
// A dataset is a directory of episode_<id>.hdf5 files plus manifest.json:
//   {"schema": "hilumi.dataset", "schema_version": 1, "name": "...",
//    "total_frames": N,
//    "episodes": [{"file": "episode_x.hdf5", "episode_id": "x", "frames": 123,
//                  "sha256": "<64 hex>", "stream": "base", "round": 0,
//                  "site": "...", "station": "...", "truncated": false}, ...]}
// Entries are sorted by file name, so the manifest of the same files is the
// same bytes. CheckDataset() lists every defect of a directory.
// Threading: free functions; see hdf5_episode.h for HDF5 locking.
#ifndef HILUMI_DATASET_MANIFEST_H_
#define HILUMI_DATASET_MANIFEST_H_

#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/dataset/episode.h"

namespace hilumi::dataset {

inline constexpr const char* kManifestFileName = "manifest.json";
// A manifest.json larger than this is refused (about 250,000 episodes).
inline constexpr size_t kMaxManifestBytes = size_t{64} << 20;

struct ManifestEntry {
  std::string file;  // file name inside the dataset directory
  std::string episode_id;
  size_t frames = 0;
  std::string sha256;  // lower-case hex of the whole file
  EpisodeStream stream = EpisodeStream::kBase;
  int64_t round = 0;
  std::string site;
  std::string station;
  bool truncated = false;
};

struct Manifest {
  std::string name;                     // dataset name, e.g. "D0" or "r2-policy"
  std::vector<ManifestEntry> episodes;  // sorted by file
  size_t total_frames = 0;
};

// Scans `dir` for episode_*.hdf5, hashes them and reads their headers.
Result<Manifest> BuildManifest(const std::string& dir, const std::string& name);
// Writes dir/manifest.json atomically (temp file, fsync, rename).
Status WriteManifest(const std::string& dir, const Manifest& manifest);
// Builds and writes the manifest of `dir` in one step.
Result<Manifest> IndexDataset(const std::string& dir, const std::string& name);
// Reads and validates dir/manifest.json (shape only; CheckDataset verifies files).
Result<Manifest> ReadManifest(const std::string& dir);

// Every defect of a dataset directory: manifest missing or malformed, listed
// files missing, checksum or frame-count mismatch, episode files not in the
// manifest, and each file's own defects (FindEpisodeDefects), prefixed with the
// file name. Empty when the dataset is sound.
std::vector<std::string> CheckDataset(const std::string& dir);

// The episode file paths of a checked manifest, in manifest order.
std::vector<std::string> EpisodePaths(const std::string& dir, const Manifest& manifest);

}  // namespace hilumi::dataset

#endif  // HILUMI_DATASET_MANIFEST_H_
