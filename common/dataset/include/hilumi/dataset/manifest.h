// Dataset directories and their manifest.
//
// A dataset is a directory of episode_<id>.hdf5 files plus manifest.json:
//   {"schema": "hilumi.dataset", "schema_version": 1, "name": "...",
//    "total_frames": N,
//    "episodes": [{"file": "episode_x.hdf5", "episode_id": "x", "frames": 123,
//                  "sha256": "<64 hex>", "stream": "base", "round": 0,
//                  "site": "...", "station": "...", "truncated": false}, ...]}
// Entries are sorted by file name, so the manifest of the same files is the
// same bytes. Nothing else belongs in the directory. CheckDataset() lists
// every defect of a directory.
// Threading: free functions; see hdf5_episode.h for HDF5 locking.
#ifndef HILUMI_DATASET_MANIFEST_H_
#define HILUMI_DATASET_MANIFEST_H_

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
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

// True for names of the form episode_<id>.hdf5 with a valid id (ValidateEpisodeId).
bool IsEpisodeFileName(std::string_view name);

// Scans `dir` for episode_*.hdf5 and reads each once, for its hash and its header.
Result<Manifest> BuildManifest(const std::string& dir, const std::string& name);
// Writes dir/manifest.json atomically (temp file, fsync, rename).
Status WriteManifest(const std::string& dir, const Manifest& manifest);
// Builds and writes the manifest of `dir` in one step.
Result<Manifest> IndexDataset(const std::string& dir, const std::string& name);

// What a manifest's text says, and every defect found in it. `manifest` is set when the text
// is a hilumi manifest at all (JSON object, schema, version, an episodes array); entries that
// are malformed are left out of it and listed, and so is a total_frames that disagrees with
// the entries. `name` (e.g. the file path) prefixes the defects.
struct ManifestParse {
  std::optional<Manifest> manifest;
  std::vector<std::string> defects;
  // The "file" strings of the malformed entries that have one: listed, but
  // only as a defect (CheckDataset does not call such a file unlisted).
  std::vector<std::string> malformed_files;
};
ManifestParse ParseManifest(std::string_view text, const std::string& name);

// Reads and validates dir/manifest.json (shape only; CheckDataset verifies files). Any defect
// ParseManifest() finds is an error.
Result<Manifest> ReadManifest(const std::string& dir);

// The result of checking a dataset directory.
struct DatasetReport {
  // Every defect: manifest missing or malformed (each bad entry, a wrong total), listed files
  // missing, SHA-256 or frame-count or episode-id mismatches, episode files not listed, files
  // that do not belong in a dataset, and each episode file's own defects (InspectEpisode),
  // prefixed with the file name. Empty when the dataset is sound.
  std::vector<std::string> defects;
  size_t episodes = 0;  // episode files found and readable
  size_t frames = 0;    // their frames
};
DatasetReport CheckDataset(const std::string& dir);

// The episode file paths of a checked manifest, in manifest order.
std::vector<std::string> EpisodePaths(const std::string& dir, const Manifest& manifest);

}  // namespace hilumi::dataset

#endif  // HILUMI_DATASET_MANIFEST_H_
