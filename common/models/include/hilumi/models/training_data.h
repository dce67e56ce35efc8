// Episodes loaded for training or scoring: per-frame features and actions.
//
// LoadDataset() reads a dataset directory through its manifest, refuses
// files whose SHA-256 no longer matches (never trains on silently changed
// data), and computes ObservationFeatures() for every frame. Each file is read
// once: the bytes that are hashed are the bytes that are parsed.
// Threading: free functions.
#ifndef HILUMI_MODELS_TRAINING_DATA_H_
#define HILUMI_MODELS_TRAINING_DATA_H_

#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/dataset/episode.h"
#include "hilumi/dataset/manifest.h"
#include "hilumi/models/model_file.h"

namespace hilumi::models {

struct EpisodeData {
  dataset::EpisodeMeta meta;
  std::string file;                              // path it came from
  Matrix features;                               // L x kFeatureSize
  std::vector<dataset::PoseVector> qpos;         // L
  std::vector<dataset::PoseVector> action;       // L
  std::vector<dataset::PoseVector> action_tail;  // the actions after action[L-1] (episode.h)
  size_t size() const { return qpos.size(); }
  // The actions after frame 0 in order: `action`, then `action_tail`.
  size_t known_actions() const { return action.size() + action_tail.size(); }
  const dataset::PoseVector& known_action(size_t i) const {
    return i < action.size() ? action[i] : action_tail[i - action.size()];
  }
};

// Features of every frame of one episode.
Result<EpisodeData> ComputeEpisodeData(const dataset::Episode& episode, const std::string& file);

struct DatasetData {
  std::string dir;
  dataset::Manifest manifest;
  std::string manifest_sha256;  // of manifest.json as read
  std::vector<EpisodeData> episodes;
  size_t frames() const;
};

// `progress(done_frames, total_frames)` is called once the manifest is read (done = 0) and
// after each episode, if set.
Result<DatasetData> LoadDataset(const std::string& dir,
                                const std::function<void(size_t, size_t)>& progress = nullptr);

// What a model records of its training data: {"dir", "name", "manifest_sha256",
// "episodes", "total_frames", "files": [{"file", "frames", "sha256", "stream"}]}.
nlohmann::json Provenance(const DatasetData& data);

}  // namespace hilumi::models

#endif  // HILUMI_MODELS_TRAINING_DATA_H_
