#include "hilumi/dataset/manifest.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <set>

#include "hilumi/base/file_util.h"
#include "hilumi/base/sha256.h"
#include "hilumi/dataset/hdf5_episode.h"

namespace hilumi::dataset {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr const char* kSchema = "hilumi.dataset";
constexpr int64_t kManifestVersion = 1;

bool IsEpisodeFileName(const std::string& name) {
  return name.size() > 13 && name.rfind("episode_", 0) == 0 &&
         name.compare(name.size() - 5, 5, ".hdf5") == 0;
}

json EntryToJson(const ManifestEntry& e) {
  return {{"file", e.file},
          {"episode_id", e.episode_id},
          {"frames", e.frames},
          {"sha256", e.sha256},
          {"stream", std::string(EpisodeStreamName(e.stream))},
          {"round", e.round},
          {"site", e.site},
          {"station", e.station},
          {"truncated", e.truncated}};
}

Result<ManifestEntry> EntryFromJson(const json& j, size_t index) {
  const std::string where = "episodes[" + std::to_string(index) + "]";
  if (!j.is_object()) return InvalidArgumentError(where + ": expected an object");
  ManifestEntry e;
  try {
    e.file = j.at("file").get<std::string>();
    e.episode_id = j.at("episode_id").get<std::string>();
    e.frames = j.at("frames").get<size_t>();
    e.sha256 = j.at("sha256").get<std::string>();
    HILUMI_ASSIGN_OR_RETURN(e.stream, ParseEpisodeStream(j.at("stream").get<std::string>()));
    e.round = j.at("round").get<int64_t>();
    e.site = j.at("site").get<std::string>();
    e.station = j.at("station").get<std::string>();
    e.truncated = j.at("truncated").get<bool>();
  } catch (const json::exception& ex) {
    return InvalidArgumentError(where + ": " + ex.what());
  }
  if (!IsEpisodeFileName(e.file) || e.file.find('/') != std::string::npos) {
    return InvalidArgumentError(where + ".file: '" + e.file +
                                "' is not an episode_<id>.hdf5 name inside the directory");
  }
  if (e.sha256.size() != 64) {
    return InvalidArgumentError(where + ".sha256: expected 64 hex characters");
  }
  return e;
}

}  // namespace

Result<Manifest> BuildManifest(const std::string& dir, const std::string& name) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return NotFoundError(dir + ": not a directory");
  std::vector<std::string> files;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string file = entry.path().filename().string();
    if (entry.is_regular_file() && IsEpisodeFileName(file)) files.push_back(file);
  }
  std::sort(files.begin(), files.end());
  Manifest m;
  m.name = name;
  for (const std::string& file : files) {
    const std::string path = (fs::path(dir) / file).string();
    HILUMI_ASSIGN_OR_RETURN(EpisodeHeader header, ReadEpisodeHeader(path));
    HILUMI_ASSIGN_OR_RETURN(std::string sha, Sha256File(path));
    ManifestEntry e;
    e.file = file;
    e.episode_id = header.meta.episode_id;
    e.frames = header.frames;
    e.sha256 = sha;
    e.stream = header.meta.stream;
    e.round = header.meta.round;
    e.site = header.meta.site;
    e.station = header.meta.station;
    e.truncated = header.meta.truncated;
    m.total_frames += e.frames;
    m.episodes.push_back(std::move(e));
  }
  return m;
}

Status WriteManifest(const std::string& dir, const Manifest& manifest) {
  json episodes = json::array();
  for (const auto& e : manifest.episodes) episodes.push_back(EntryToJson(e));
  json doc = {{"schema", kSchema},
              {"schema_version", kManifestVersion},
              {"name", manifest.name},
              {"total_frames", manifest.total_frames},
              {"episodes", episodes}};
  return WriteFileAtomically((fs::path(dir) / kManifestFileName).string(), doc.dump(2) + "\n");
}

Result<Manifest> IndexDataset(const std::string& dir, const std::string& name) {
  HILUMI_ASSIGN_OR_RETURN(Manifest m, BuildManifest(dir, name));
  HILUMI_RETURN_IF_ERROR(WriteManifest(dir, m));
  return m;
}

Result<Manifest> ReadManifest(const std::string& dir) {
  const std::string path = (fs::path(dir) / kManifestFileName).string();
  HILUMI_ASSIGN_OR_RETURN(std::string text, ReadFileBytes(path, kMaxManifestBytes));
  json doc;
  try {
    doc = json::parse(text);
  } catch (const json::exception& ex) {
    return InvalidArgumentError(path + ": not valid JSON: " + ex.what());
  }
  if (!doc.is_object() || doc.value("schema", "") != kSchema) {
    return InvalidArgumentError(
        path + ": not a hilumi dataset manifest (schema != " + std::string(kSchema) + ")");
  }
  if (doc.value("schema_version", int64_t{0}) != kManifestVersion) {
    return InvalidArgumentError(path + ": schema_version " +
                                doc.value("schema_version", json()).dump() + ", expected " +
                                std::to_string(kManifestVersion));
  }
  Manifest m;
  try {
    m.name = doc.at("name").get<std::string>();
    m.total_frames = doc.at("total_frames").get<size_t>();
    const json& eps = doc.at("episodes");
    if (!eps.is_array()) return InvalidArgumentError(path + ": episodes is not an array");
    for (size_t i = 0; i < eps.size(); ++i) {
      auto e = EntryFromJson(eps[i], i);
      if (!e.ok()) return e.status().WithContext(path);
      m.episodes.push_back(std::move(*e));
    }
  } catch (const json::exception& ex) {
    return InvalidArgumentError(path + ": " + ex.what());
  }
  size_t sum = 0;
  for (const auto& e : m.episodes) sum += e.frames;
  if (sum != m.total_frames) {
    return InvalidArgumentError(path + ": total_frames " + std::to_string(m.total_frames) +
                                " but the episodes add up to " + std::to_string(sum));
  }
  return m;
}

std::vector<std::string> CheckDataset(const std::string& dir) {
  std::vector<std::string> defects;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return {dir + ": not a directory"};
  auto manifest = ReadManifest(dir);
  if (!manifest.ok()) {
    defects.push_back(manifest.status().message());
  }
  std::set<std::string> on_disk;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string file = entry.path().filename().string();
    if (IsEpisodeFileName(file)) on_disk.insert(file);
  }
  std::set<std::string> listed;
  std::set<std::string> checked;
  if (manifest.ok()) {
    for (const auto& e : manifest->episodes) {
      if (!listed.insert(e.file).second) {
        defects.push_back(e.file + ": listed twice in the manifest");
        continue;
      }
      const std::string path = (fs::path(dir) / e.file).string();
      if (!on_disk.count(e.file)) {
        defects.push_back(e.file + ": listed in the manifest but missing");
        continue;
      }
      auto sha = Sha256File(path);
      if (!sha.ok()) {
        defects.push_back(e.file + ": " + sha.status().message());
      } else if (*sha != e.sha256) {
        defects.push_back(e.file + ": SHA-256 " + *sha + " does not match the manifest's " +
                          e.sha256);
      }
      const EpisodeInspection inspection = InspectEpisodeFile(path);
      for (const std::string& d : inspection.defects) defects.push_back(e.file + ": " + d);
      checked.insert(e.file);
      const auto& header = inspection.header;
      if (header && header->frames != e.frames) {
        defects.push_back(e.file + ": " + std::to_string(header->frames) +
                          " frames, the manifest says " + std::to_string(e.frames));
      }
      if (header && header->meta.episode_id != e.episode_id) {
        defects.push_back(e.file + ": episode_id '" + header->meta.episode_id +
                          "', the manifest says '" + e.episode_id + "'");
      }
    }
  }
  for (const std::string& file : on_disk) {
    if (manifest.ok() && !listed.count(file)) {
      defects.push_back(file + ": on disk but not in the manifest");
    }
    if (!checked.count(file)) {
      for (const std::string& d : FindEpisodeDefects((fs::path(dir) / file).string())) {
        defects.push_back(file + ": " + d);
      }
    }
  }
  return defects;
}

std::vector<std::string> EpisodePaths(const std::string& dir, const Manifest& manifest) {
  std::vector<std::string> out;
  for (const auto& e : manifest.episodes) out.push_back((fs::path(dir) / e.file).string());
  return out;
}

}  // namespace hilumi::dataset
