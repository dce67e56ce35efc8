#include "hilumi/models/training_data.h"

#include <filesystem>

#include "hilumi/base/file_util.h"
#include "hilumi/base/sha256.h"
#include "hilumi/dataset/hdf5_episode.h"
#include "hilumi/models/features.h"

namespace hilumi::models {

size_t DatasetData::frames() const {
  size_t n = 0;
  for (const auto& e : episodes) n += e.size();
  return n;
}

Result<EpisodeData> ComputeEpisodeData(const dataset::Episode& episode, const std::string& file) {
  EpisodeData out;
  out.meta = episode.meta;
  out.file = file;
  out.qpos = episode.qpos;
  out.action = episode.action;
  out.action_tail = episode.action_tail;
  out.features.resize(static_cast<Eigen::Index>(episode.size()), kFeatureSize);
  for (size_t t = 0; t < episode.size(); ++t) {
    auto f = ObservationFeatures(episode.wrist[t], episode.third[t], episode.qpos[t]);
    if (!f.ok()) return f.status().WithContext(file + " frame " + std::to_string(t));
    out.features.row(static_cast<Eigen::Index>(t)) = f->transpose();
  }
  return out;
}

Result<DatasetData> LoadDataset(const std::string& dir,
                                const std::function<void(size_t, size_t)>& progress) {
  DatasetData data;
  data.dir = dir;
  const std::string manifest_path =
      (std::filesystem::path(dir) / dataset::kManifestFileName).string();
  // The manifest and every episode are read once; the hash and the parse see the same bytes.
  HILUMI_ASSIGN_OR_RETURN(std::string manifest_text,
                          ReadFileBytes(manifest_path, dataset::kMaxManifestBytes));
  dataset::ManifestParse parsed = dataset::ParseManifest(manifest_text, manifest_path);
  if (!parsed.defects.empty()) {
    return InvalidArgumentError(parsed.defects.front() + "; run `hilumi dataset check " + dir +
                                "`");
  }
  data.manifest = std::move(*parsed.manifest);
  data.manifest_sha256 = Sha256Hex(manifest_text);
  if (progress) progress(0, data.manifest.total_frames);
  size_t done = 0;
  for (const auto& entry : data.manifest.episodes) {
    const std::string path = (std::filesystem::path(dir) / entry.file).string();
    HILUMI_ASSIGN_OR_RETURN(std::string bytes, ReadFileBytes(path, dataset::kMaxEpisodeFileBytes));
    if (Sha256Hex(bytes) != entry.sha256) {
      return DataLossError(path + ": SHA-256 does not match " + manifest_path +
                           " (changed after indexing?); run `hilumi dataset check " + dir + "`");
    }
    HILUMI_ASSIGN_OR_RETURN(dataset::Episode episode, dataset::ParseEpisode(bytes, path));
    if (episode.size() != entry.frames) {
      return DataLossError(path + ": " + std::to_string(episode.size()) + " frames, " +
                           manifest_path + " says " + std::to_string(entry.frames));
    }
    bytes = std::string();  // the episode is decoded; release the file image
    HILUMI_ASSIGN_OR_RETURN(EpisodeData e, ComputeEpisodeData(episode, path));
    done += e.size();
    data.episodes.push_back(std::move(e));
    if (progress) progress(done, data.manifest.total_frames);
  }
  return data;
}

nlohmann::json Provenance(const DatasetData& data) {
  nlohmann::json files = nlohmann::json::array();
  for (const auto& e : data.manifest.episodes) {
    files.push_back({{"file", e.file},
                     {"frames", e.frames},
                     {"sha256", e.sha256},
                     {"stream", std::string(dataset::EpisodeStreamName(e.stream))}});
  }
  return {{"dir", data.dir},
          {"name", data.manifest.name},
          {"manifest_sha256", data.manifest_sha256},
          {"episodes", data.manifest.episodes.size()},
          {"total_frames", data.manifest.total_frames},
          {"files", files}};
}

}  // namespace hilumi::models
