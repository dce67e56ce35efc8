#include "hilumi/dataset/manifest.h"

#include <algorithm>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <set>

#include "hilumi/base/file_util.h"
#include "hilumi/base/json.h"
#include "hilumi/base/sha256.h"
#include "hilumi/dataset/hdf5_episode.h"

namespace hilumi::dataset {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr const char* kSchema = "hilumi.dataset";
constexpr int64_t kManifestVersion = 1;
constexpr std::string_view kEpisodePrefix = "episode_";
constexpr std::string_view kEpisodeSuffix = ".hdf5";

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

bool IsLowerHex(const std::string& s) {
  return std::all_of(s.begin(), s.end(),
                     [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
}

// Reads field `key` of `j` with `check` (a json type predicate); the error names the field.
template <typename T, typename Check>
Status Take(const json& j, const char* key, const std::string& where, const char* expected,
            Check check, T& out) {
  auto it = j.find(key);
  if (it == j.end()) return InvalidArgumentError(where + "." + key + ": missing");
  if (!check(*it)) {
    return InvalidArgumentError(where + "." + key + ": is " + it->dump() + ", expected " +
                                expected);
  }
  out = it->template get<T>();
  return Status::Ok();
}

bool IsString(const json& j) { return j.is_string(); }
bool IsCount(const json& j) { return j.is_number_unsigned(); }
bool IsInteger(const json& j) { return j.is_number_integer(); }
bool IsBool(const json& j) { return j.is_boolean(); }

Result<ManifestEntry> EntryFromJson(const json& j, size_t index) {
  const std::string where = "episodes[" + std::to_string(index) + "]";
  if (!j.is_object()) return InvalidArgumentError(where + ": expected an object");
  ManifestEntry e;
  std::string stream;
  HILUMI_RETURN_IF_ERROR(Take(j, "file", where, "a string", IsString, e.file));
  HILUMI_RETURN_IF_ERROR(Take(j, "episode_id", where, "a string", IsString, e.episode_id));
  HILUMI_RETURN_IF_ERROR(Take(j, "frames", where, "a frame count", IsCount, e.frames));
  HILUMI_RETURN_IF_ERROR(Take(j, "sha256", where, "a string", IsString, e.sha256));
  HILUMI_RETURN_IF_ERROR(Take(j, "stream", where, "a string", IsString, stream));
  HILUMI_RETURN_IF_ERROR(Take(j, "round", where, "an integer", IsInteger, e.round));
  HILUMI_RETURN_IF_ERROR(Take(j, "site", where, "a string", IsString, e.site));
  HILUMI_RETURN_IF_ERROR(Take(j, "station", where, "a string", IsString, e.station));
  HILUMI_RETURN_IF_ERROR(Take(j, "truncated", where, "true or false", IsBool, e.truncated));
  auto parsed = ParseEpisodeStream(stream);
  if (!parsed.ok()) return parsed.status().WithContext(where + ".stream");
  e.stream = *parsed;
  if (!IsEpisodeFileName(e.file)) {
    return InvalidArgumentError(where + ".file: '" + e.file +
                                "' is not an episode_<id>.hdf5 name inside the directory");
  }
  if (e.frames > kMaxEpisodeFrames) {
    return InvalidArgumentError(where + ".frames: " + std::to_string(e.frames) +
                                ", more than the " + std::to_string(kMaxEpisodeFrames) +
                                " an episode may have");
  }
  if (e.sha256.size() != 64 || !IsLowerHex(e.sha256)) {
    return InvalidArgumentError(where + ".sha256: expected 64 lower-case hex characters");
  }
  return e;
}

// Why `name`, found in a dataset directory, does not belong there.
std::string StrayReason(const fs::directory_entry& entry, const std::string& name) {
  std::error_code ec;
  if (name.size() > 8 && name.compare(name.size() - 8, 8, ".partial") == 0) {
    return "left over from an interrupted write (remove it)";
  }
  if (entry.is_directory(ec)) return "a directory; a dataset holds no subdirectories";
  if (name.rfind(kEpisodePrefix, 0) == 0 && !entry.is_regular_file(ec)) {
    return "not a regular file";
  }
  if (name.rfind(kEpisodePrefix, 0) == 0) {
    return "not an episode_<id>.hdf5 name (<id>: 1-128 of [A-Za-z0-9_.-])";
  }
  return "does not belong in a dataset (only manifest.json and episode_<id>.hdf5 files do)";
}

// One episode file, read once: its hash and what InspectEpisode() finds.
struct FileCheck {
  std::optional<std::string> sha256;
  EpisodeInspection inspection;
};

FileCheck CheckFile(const std::string& path) {
  FileCheck out;
  auto bytes = ReadFileBytes(path, kMaxEpisodeFileBytes);
  if (!bytes.ok()) {
    out.inspection.defects.push_back(bytes.status().message());
    return out;
  }
  out.sha256 = Sha256Hex(*bytes);
  out.inspection = InspectEpisode(*bytes);
  return out;
}

}  // namespace

bool IsEpisodeFileName(std::string_view name) {
  if (name.size() <= kEpisodePrefix.size() + kEpisodeSuffix.size()) return false;
  if (name.substr(0, kEpisodePrefix.size()) != kEpisodePrefix) return false;
  if (name.substr(name.size() - kEpisodeSuffix.size()) != kEpisodeSuffix) return false;
  const std::string_view id = name.substr(
      kEpisodePrefix.size(), name.size() - kEpisodePrefix.size() - kEpisodeSuffix.size());
  return ValidateEpisodeId(id).ok();
}

Result<Manifest> BuildManifest(const std::string& dir, const std::string& name) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return NotFoundError(dir + ": not a directory");
  std::vector<std::string> files;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string file = it->path().filename().string();
    if (it->is_regular_file(ec) && IsEpisodeFileName(file)) files.push_back(file);
  }
  if (ec) return ErrnoStatus(ec.value(), dir + ": cannot list the directory");
  std::sort(files.begin(), files.end());
  Manifest m;
  m.name = name;
  for (const std::string& file : files) {
    const std::string path = (fs::path(dir) / file).string();
    HILUMI_ASSIGN_OR_RETURN(std::string bytes, ReadFileBytes(path, kMaxEpisodeFileBytes));
    HILUMI_ASSIGN_OR_RETURN(EpisodeHeader header, ParseEpisodeHeader(bytes, path));
    ManifestEntry e;
    e.file = file;
    e.episode_id = header.meta.episode_id;
    e.frames = header.frames;
    e.sha256 = Sha256Hex(bytes);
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

ManifestParse ParseManifest(std::string_view text, const std::string& name) {
  ManifestParse out;
  auto doc = ParseJson(text, name);
  if (!doc.ok()) {
    out.defects.push_back(doc.status().message());
    return out;
  }
  auto fail = [&](const std::string& why) {
    out.defects.push_back(name + ": " + why);
    return out;
  };
  if (!doc->is_object()) return fail("not a JSON object, expected a hilumi dataset manifest");
  auto schema = doc->find("schema");
  if (schema == doc->end() || *schema != kSchema) {
    return fail("not a hilumi dataset manifest (schema != " + std::string(kSchema) + ")");
  }
  auto version = doc->find("schema_version");
  if (version == doc->end() || !version->is_number_integer() || *version != kManifestVersion) {
    return fail("schema_version " + (version == doc->end() ? "missing" : version->dump()) +
                ", expected " + std::to_string(kManifestVersion));
  }
  auto episodes = doc->find("episodes");
  if (episodes == doc->end() || !episodes->is_array()) {
    return fail("episodes: missing or not an array");
  }
  Manifest m;
  if (auto st = Take(*doc, "name", "$", "a string", IsString, m.name); !st.ok()) {
    out.defects.push_back(name + ": " + st.message());
  }
  bool total_ok = true;
  if (auto st = Take(*doc, "total_frames", "$", "a frame count", IsCount, m.total_frames);
      !st.ok()) {
    out.defects.push_back(name + ": " + st.message());
    total_ok = false;
  }
  size_t sum = 0;
  bool entries_ok = true;
  for (size_t i = 0; i < episodes->size(); ++i) {
    auto e = EntryFromJson((*episodes)[i], i);
    if (!e.ok()) {
      out.defects.push_back(name + ": " + e.status().message());
      const json& entry = (*episodes)[i];
      if (entry.is_object() && entry.contains("file") && entry["file"].is_string()) {
        out.malformed_files.push_back(entry["file"].get<std::string>());
      }
      entries_ok = false;
      continue;
    }
    sum += e->frames;
    m.episodes.push_back(std::move(*e));
  }
  if (total_ok && entries_ok && sum != m.total_frames) {
    out.defects.push_back(name + ": total_frames " + std::to_string(m.total_frames) +
                          " but the episodes add up to " + std::to_string(sum));
  }
  out.manifest = std::move(m);
  return out;
}

Result<Manifest> ReadManifest(const std::string& dir) {
  const std::string path = (fs::path(dir) / kManifestFileName).string();
  HILUMI_ASSIGN_OR_RETURN(std::string text, ReadFileBytes(path, kMaxManifestBytes));
  ManifestParse parsed = ParseManifest(text, path);
  if (!parsed.defects.empty()) {
    const size_t more = parsed.defects.size() - 1;
    return InvalidArgumentError(
        parsed.defects.front() +
        (more > 0 ? " (and " + std::to_string(more) + " more; run `hilumi dataset check`)" : ""));
  }
  return std::move(*parsed.manifest);
}

DatasetReport CheckDataset(const std::string& dir) {
  DatasetReport report;
  auto& defects = report.defects;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return {{dir + ": not a directory"}, 0, 0};

  // What is in the directory: episode files, the manifest, and anything else.
  std::vector<std::string> on_disk;
  bool has_manifest = false;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string file = it->path().filename().string();
    std::error_code type_ec;
    if (file == kManifestFileName) {
      has_manifest = it->is_regular_file(type_ec);  // anything else is reported below
    } else if (IsEpisodeFileName(file) && it->is_regular_file(type_ec)) {
      on_disk.push_back(file);
    } else {
      defects.push_back(file + ": " + StrayReason(*it, file));
    }
  }
  if (ec) defects.push_back(ErrnoStatus(ec.value(), dir + ": cannot list the directory").message());
  std::sort(on_disk.begin(), on_disk.end());
  std::sort(defects.begin(), defects.end());

  // The manifest, with every defect of its own.
  const std::string manifest_path = (fs::path(dir) / kManifestFileName).string();
  std::optional<Manifest> manifest;
  std::set<std::string> malformed;  // files named by entries already reported as malformed
  if (!has_manifest) {
    defects.push_back(manifest_path +
                      ": missing or not a regular file (run `hilumi dataset "
                      "index` to write one)");
  } else if (auto text = ReadFileBytes(manifest_path, kMaxManifestBytes); !text.ok()) {
    defects.push_back(text.status().message());
  } else {
    ManifestParse parsed = ParseManifest(*text, manifest_path);
    defects.insert(defects.end(), parsed.defects.begin(), parsed.defects.end());
    manifest = std::move(parsed.manifest);
    malformed.insert(parsed.malformed_files.begin(), parsed.malformed_files.end());
  }
  std::map<std::string, const ManifestEntry*> listed;
  if (manifest) {
    for (const ManifestEntry& e : manifest->episodes) {
      if (!listed.emplace(e.file, &e).second) {
        defects.push_back(e.file + ": listed twice in the manifest");
      }
    }
    const std::set<std::string> present(on_disk.begin(), on_disk.end());
    for (const auto& [file, entry] : listed) {
      if (!present.count(file)) defects.push_back(file + ": listed in the manifest but missing");
    }
  }

  // Every episode file, each read once for its hash and its contents.
  for (const std::string& file : on_disk) {
    const FileCheck check = CheckFile((fs::path(dir) / file).string());
    for (const std::string& d : check.inspection.defects) defects.push_back(file + ": " + d);
    const auto& header = check.inspection.header;
    if (header) {
      ++report.episodes;
      report.frames += header->frames;
      if (EpisodeFileName(header->meta.episode_id) != file) {
        defects.push_back(file + ": episode_id '" + header->meta.episode_id +
                          "' does not match the file name");
      }
    }
    if (!manifest) continue;
    auto it = listed.find(file);
    if (it == listed.end()) {
      if (!malformed.count(file)) defects.push_back(file + ": on disk but not in the manifest");
      continue;
    }
    const ManifestEntry& e = *it->second;
    if (check.sha256 && *check.sha256 != e.sha256) {
      defects.push_back(file + ": SHA-256 " + *check.sha256 + " does not match the manifest's " +
                        e.sha256);
    }
    if (header && header->frames != e.frames) {
      defects.push_back(file + ": " + std::to_string(header->frames) +
                        " frames, the manifest says " + std::to_string(e.frames));
    }
    if (header && header->meta.episode_id != e.episode_id) {
      defects.push_back(file + ": episode_id '" + header->meta.episode_id +
                        "', the manifest says '" + e.episode_id + "'");
    }
  }
  return report;
}

std::vector<std::string> EpisodePaths(const std::string& dir, const Manifest& manifest) {
  std::vector<std::string> out;
  for (const auto& e : manifest.episodes) out.push_back((fs::path(dir) / e.file).string());
  return out;
}

}  // namespace hilumi::dataset
