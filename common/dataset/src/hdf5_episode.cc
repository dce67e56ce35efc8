#include "hilumi/dataset/hdf5_episode.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string_view>

#include "episode_reader.h"
#include "hdf5_util.h"
#include "hilumi/base/file_util.h"
#include "hilumi/dataset/image.h"

namespace hilumi::dataset {
namespace {

using h5::Handle;

constexpr const char* kCameras[] = {"wrist", "third"};
constexpr size_t kMaxDefectsPerArray = 5;

Status WriteAttributes(hid_t root, const Episode& e) {
  const EpisodeMeta& m = e.meta;
  HILUMI_RETURN_IF_ERROR(h5::WriteInt64Attr(root, "schema_version", kSchemaVersion));
  HILUMI_RETURN_IF_ERROR(h5::WriteStringAttr(root, "episode_id", m.episode_id));
  HILUMI_RETURN_IF_ERROR(h5::WriteStringAttr(root, "task", m.task));
  HILUMI_RETURN_IF_ERROR(h5::WriteStringAttr(root, "site", m.site));
  HILUMI_RETURN_IF_ERROR(h5::WriteStringAttr(root, "station", m.station));
  HILUMI_RETURN_IF_ERROR(h5::WriteStringAttr(root, "operator", m.operator_id));
  HILUMI_RETURN_IF_ERROR(h5::WriteInt64Attr(root, "round", m.round));
  HILUMI_RETURN_IF_ERROR(
      h5::WriteStringAttr(root, "stream", std::string(EpisodeStreamName(m.stream))));
  HILUMI_RETURN_IF_ERROR(h5::WriteStringAttr(root, "trigger_kind", m.trigger.kind));
  HILUMI_RETURN_IF_ERROR(h5::WriteDoubleAttr(root, "trigger_score", m.trigger.score));
  HILUMI_RETURN_IF_ERROR(h5::WriteDoubleAttr(root, "trigger_threshold", m.trigger.threshold));
  HILUMI_RETURN_IF_ERROR(h5::WriteInt64Attr(root, "trigger_frame", m.trigger.frame));
  HILUMI_RETURN_IF_ERROR(h5::WriteInt64Attr(root, "truncated", m.truncated ? 1 : 0));
  HILUMI_RETURN_IF_ERROR(h5::WriteInt64Attr(root, "sim", m.simulated ? 1 : 0));
  HILUMI_RETURN_IF_ERROR(h5::WriteDoubleAttr(root, "fps", m.fps));
  HILUMI_RETURN_IF_ERROR(h5::WriteStringAttr(root, "qpos_layout", kPoseLayout));
  HILUMI_RETURN_IF_ERROR(h5::WriteStringAttr(root, "image_encoding", "jpeg"));
  return Status::Ok();
}

Status WritePoses(hid_t parent, const std::string& name, const std::vector<PoseVector>& poses) {
  return h5::WriteDataset(parent, name, H5T_IEEE_F32LE, H5T_NATIVE_FLOAT,
                          {poses.size(), static_cast<hsize_t>(kPoseSize)}, poses.data());
}

Status WriteCamera(hid_t images, hid_t sizes, const std::string& name,
                   const std::vector<std::vector<uint8_t>>& frames) {
  size_t width = 0;
  for (const auto& f : frames) width = std::max(width, f.size());
  std::vector<uint8_t> padded(frames.size() * width, 0);
  std::vector<uint32_t> lengths(frames.size());
  for (size_t t = 0; t < frames.size(); ++t) {
    std::copy(frames[t].begin(), frames[t].end(), padded.begin() + t * width);
    lengths[t] = static_cast<uint32_t>(frames[t].size());
  }
  HILUMI_RETURN_IF_ERROR(h5::WriteDataset(images, name, H5T_STD_U8LE, H5T_NATIVE_UINT8,
                                          {frames.size(), width}, padded.data()));
  return h5::WriteDataset(sizes, name, H5T_STD_U32LE, H5T_NATIVE_UINT32, {frames.size()},
                          lengths.data());
}

Status WriteBody(hid_t file, const Episode& e) {
  Handle root(H5Gopen2(file, "/", H5P_DEFAULT), H5Gclose);
  HILUMI_RETURN_IF_ERROR(WriteAttributes(root.get(), e));
  HILUMI_ASSIGN_OR_RETURN(Handle obs, h5::CreateGroup(file, "observations"));
  HILUMI_ASSIGN_OR_RETURN(Handle images, h5::CreateGroup(obs.get(), "images"));
  HILUMI_ASSIGN_OR_RETURN(Handle sizes, h5::CreateGroup(obs.get(), "image_sizes"));
  HILUMI_RETURN_IF_ERROR(WritePoses(obs.get(), "qpos", e.qpos));
  HILUMI_RETURN_IF_ERROR(WriteCamera(images.get(), sizes.get(), "wrist", e.wrist));
  HILUMI_RETURN_IF_ERROR(WriteCamera(images.get(), sizes.get(), "third", e.third));
  HILUMI_RETURN_IF_ERROR(WritePoses(file, "action", e.action));
  HILUMI_RETURN_IF_ERROR(h5::WriteDataset(file, "timestamp", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE,
                                          {e.timestamp.size()}, e.timestamp.data()));
  return h5::WriteDataset(file, "frame_id", H5T_STD_I64LE, H5T_NATIVE_INT64, {e.frame_id.size()},
                          e.frame_id.data());
}

using Loaded = LoadedEpisode;

void AddDefect(std::vector<std::string>& defects, std::string text) {
  defects.push_back(std::move(text));
}

void LoadMeta(hid_t root, Loaded& out) {
  EpisodeMeta& m = out.episode.meta;
  // Reads one required attribute into `field` with `read` (h5::Read*Attr), or records why not.
  auto take = [&](const char* name, auto& field, auto read) {
    auto r = read(root, name);
    if (!r.ok()) {
      AddDefect(out.defects, "@" + std::string(name) + ": " + r.status().message());
    } else if (!r->has_value()) {
      AddDefect(out.defects, "@" + std::string(name) + ": missing attribute");
    } else {
      field = **r;
    }
  };
  auto str = [&](const char* name, std::string& field) { take(name, field, h5::ReadStringAttr); };
  auto i64 = [&](const char* name, int64_t& field) { take(name, field, h5::ReadInt64Attr); };
  auto f64 = [&](const char* name, double& field) { take(name, field, h5::ReadDoubleAttr); };
  int64_t schema = kSchemaVersion;
  i64("schema_version", schema);
  if (schema > kSchemaVersion) {
    AddDefect(out.defects, "@schema_version: " + std::to_string(schema) +
                               " is newer than this hilumi reads (" +
                               std::to_string(kSchemaVersion) + ")");
  } else if (schema < 1) {
    AddDefect(out.defects, "@schema_version: " + std::to_string(schema) + " is not valid");
  }
  str("episode_id", m.episode_id);
  str("task", m.task);
  str("site", m.site);
  str("station", m.station);
  str("operator", m.operator_id);
  i64("round", m.round);
  std::string stream = "base";
  str("stream", stream);
  auto parsed = ParseEpisodeStream(stream);
  if (!parsed.ok()) {
    AddDefect(out.defects, "@stream: " + parsed.status().message());
  } else {
    m.stream = *parsed;
  }
  str("trigger_kind", m.trigger.kind);
  f64("trigger_score", m.trigger.score);
  f64("trigger_threshold", m.trigger.threshold);
  i64("trigger_frame", m.trigger.frame);
  int64_t truncated = 0, sim = 0;
  i64("truncated", truncated);
  i64("sim", sim);
  m.truncated = truncated != 0;
  m.simulated = sim != 0;
  f64("fps", m.fps);
  std::string layout = kPoseLayout;
  str("qpos_layout", layout);
  if (layout != kPoseLayout) {
    AddDefect(out.defects, "@qpos_layout: '" + layout + "', expected '" + kPoseLayout + "'");
  }
}

// Checks that `path` is a (frames, cols) array of class `cls`; returns frames or nullopt.
std::optional<size_t> ExpectMatrix(hid_t file, const std::string& path, H5T_class_t cls,
                                   std::optional<hsize_t> cols, Loaded& out) {
  auto shape = h5::DescribeDataset(file, path);
  if (!shape.ok()) {
    AddDefect(out.defects, shape.status().message());
    return std::nullopt;
  }
  const size_t want_rank = cols ? 2 : 1;
  if (shape->dims.size() != want_rank || (cols && shape->dims[1] != *cols)) {
    std::string got;
    for (hsize_t d : shape->dims) got += (got.empty() ? "" : ", ") + std::to_string(d);
    AddDefect(out.defects, path + ": shape (" + got + "), expected " +
                               (cols ? "(T, " + std::to_string(*cols) + ")" : "(T,)"));
    return std::nullopt;
  }
  if (shape->type_class != cls) {
    AddDefect(out.defects,
              path + ": element type is not " + (cls == H5T_FLOAT ? "floating point" : "integer"));
    return std::nullopt;
  }
  if (shape->dims[0] > kMaxEpisodeFrames) {
    AddDefect(out.defects, path + ": " + std::to_string(shape->dims[0]) +
                               " frames, more than the " + std::to_string(kMaxEpisodeFrames) +
                               " an episode may have");
    return std::nullopt;
  }
  return shape->dims[0];
}

void LoadCamera(hid_t file, int cam, size_t frames, Loaded& out) {
  const std::string name = kCameras[cam];
  const std::string path = "/observations/images/" + name;
  auto& dest = cam == 0 ? out.episode.wrist : out.episode.third;
  auto shape = h5::DescribeDataset(file, path);
  if (!shape.ok()) {
    AddDefect(out.defects, shape.status().message());
    return;
  }
  if (shape->type_class != H5T_INTEGER || shape->type_size != 1 || shape->is_signed) {
    AddDefect(out.defects, path + ": element type is not uint8");
    return;
  }
  if (shape->dims.empty() || shape->dims[0] != frames) {
    AddDefect(out.defects, path + ": " + std::to_string(shape->dims.empty() ? 0 : shape->dims[0]) +
                               " frames, qpos has " + std::to_string(frames));
    return;
  }
  Handle ds(H5Dopen2(file, path.c_str(), H5P_DEFAULT), H5Dclose);
  if (!ds.valid()) return AddDefect(out.defects, path + ": cannot open dataset");
  dest.assign(frames, {});
  if (shape->dims.size() == 2) {  // encoded, zero-padded rows
    const hsize_t width = shape->dims[1];
    if (width > kMaxImageBytes) {
      return AddDefect(out.defects,
                       path + ": rows of " + std::to_string(width) + " bytes, more than the " +
                           std::to_string(kMaxImageBytes >> 20) + " MiB a frame may have");
    }
    std::vector<uint32_t> lengths(frames, static_cast<uint32_t>(width));
    const std::string sizes_path = "/observations/image_sizes/" + name;
    if (h5::PathExists(file, sizes_path)) {
      auto sizes = ExpectMatrix(file, sizes_path, H5T_INTEGER, std::nullopt, out);
      if (!sizes || *sizes != frames) {
        if (sizes) AddDefect(out.defects, sizes_path + ": frame count differs from qpos");
        return;
      }
      auto st = h5::ReadAll(file, sizes_path, H5T_NATIVE_UINT32, lengths.data());
      if (!st.ok()) return AddDefect(out.defects, st.message());
    }
    std::vector<uint8_t> row(width);
    size_t bad = 0;
    for (size_t t = 0; t < frames; ++t) {
      if (lengths[t] == 0 || lengths[t] > width) {
        if (bad++ < kMaxDefectsPerArray) {
          AddDefect(out.defects, sizes_path + "[" + std::to_string(t) +
                                     "]: " + std::to_string(lengths[t]) + " bytes, expected 1.." +
                                     std::to_string(width));
        }
        continue;
      }
      auto st = h5::ReadRow(ds.get(), t, width, H5T_NATIVE_UINT8, row.data());
      if (!st.ok()) return AddDefect(out.defects, path + ": " + st.message());
      dest[t].assign(row.begin(), row.begin() + lengths[t]);
    }
    return;
  }
  if (shape->dims.size() == 4 && shape->dims[3] == 3) {  // raw RGB frames
    if (shape->dims[1] == 0 || shape->dims[2] == 0 || shape->dims[1] > kMaxImageSide ||
        shape->dims[2] > kMaxImageSide) {
      return AddDefect(out.defects, path + ": raw frames of " + std::to_string(shape->dims[2]) +
                                        "x" + std::to_string(shape->dims[1]) +
                                        " pixels, expected 1.." + std::to_string(kMaxImageSide) +
                                        " a side");
    }
    // Raw frames travel to the parent as they are; EncodeRawFrames() makes PNGs of them.
    const int h = static_cast<int>(shape->dims[1]), w = static_cast<int>(shape->dims[2]);
    const size_t frame_bytes = static_cast<size_t>(h) * w * 3;
    for (size_t t = 0; t < frames; ++t) {
      dest[t].resize(frame_bytes);
      auto st = h5::ReadRow(ds.get(), t, frame_bytes, H5T_NATIVE_UINT8, dest[t].data());
      if (!st.ok()) return AddDefect(out.defects, path + ": " + st.message());
    }
    out.raw_height[cam] = h;
    out.raw_width[cam] = w;
    return;
  }
  AddDefect(out.defects, path + ": expected (T, bytes) encoded or (T, H, W, 3) raw images");
}

template <typename T>
void ReadInto(hid_t file, const std::string& path, hid_t mem_type, std::vector<T>& dest,
              size_t count, Loaded& out) {
  dest.resize(count);
  auto st = h5::ReadAll(file, path, mem_type, dest.data());
  if (!st.ok()) AddDefect(out.defects, st.message());
}

void LoadPoses(hid_t file, const std::string& path, std::vector<PoseVector>& dest, size_t frames,
               Loaded& out) {
  dest.resize(frames);
  auto st = h5::ReadAll(file, path, H5T_NATIVE_FLOAT, dest.data());
  if (!st.ok()) AddDefect(out.defects, st.message());
}

// True if an HDF5 superblock signature sits where HDF5 looks for one: at byte 0, 512, 1024, ...
bool HasHdf5Signature(std::string_view bytes) {
  static constexpr char kSignature[8] = {'\x89', 'H', 'D', 'F', '\r', '\n', '\x1a', '\n'};
  for (size_t at = 0; at + 8 <= bytes.size(); at = at == 0 ? 512 : 2 * at) {
    if (bytes.compare(at, 8, std::string_view(kSignature, 8)) == 0) return true;
  }
  return false;
}

}  // namespace

// Reads attributes and arrays of a file image; `with_images` false reads the frame count only.
LoadedEpisode LoadEpisodeInProcess(std::string_view bytes, bool with_images) {
  Loaded out;
  Handle file = h5::OpenFileImage(bytes.data(), bytes.size());
  if (!file.valid()) {
    const std::string why = h5::LastHdf5Error();
    out.defects.push_back("HDF5 cannot open it (truncated or corrupt" +
                          (why.empty() ? std::string() : ": " + why) + ")");
    return out;
  }
  Handle root(H5Gopen2(file.get(), "/", H5P_DEFAULT), H5Gclose);
  if (!root.valid()) {
    out.defects.push_back("HDF5 cannot open its root group (corrupt)");
    return out;
  }
  LoadMeta(root.get(), out);
  auto frames = ExpectMatrix(file.get(), "/observations/qpos", H5T_FLOAT, kPoseSize, out);
  auto actions = ExpectMatrix(file.get(), "/action", H5T_FLOAT, kPoseSize, out);
  auto stamps = ExpectMatrix(file.get(), "/timestamp", H5T_FLOAT, std::nullopt, out);
  auto ids = ExpectMatrix(file.get(), "/frame_id", H5T_INTEGER, std::nullopt, out);
  if (!frames) return out;
  const size_t n = *frames;
  if (n == 0) AddDefect(out.defects, "/observations/qpos: no frames");
  auto same = [&](const std::optional<size_t>& m, const char* what) {
    if (m && *m != n) {
      AddDefect(out.defects, std::string(what) + ": " + std::to_string(*m) +
                                 " frames, /observations/qpos has " + std::to_string(n));
    }
  };
  same(actions, "/action");
  same(stamps, "/timestamp");
  same(ids, "/frame_id");
  Episode& e = out.episode;
  out.header_ok = out.defects.empty();
  for (const char* cam : kCameras) {
    out.header_ok =
        out.header_ok && h5::PathExists(file.get(), std::string("/observations/images/") + cam);
  }
  if (with_images) {
    LoadPoses(file.get(), "/observations/qpos", e.qpos, n, out);
    if (actions && *actions == n) LoadPoses(file.get(), "/action", e.action, n, out);
    if (stamps && *stamps == n) {
      ReadInto(file.get(), "/timestamp", H5T_NATIVE_DOUBLE, e.timestamp, n, out);
    }
    if (ids && *ids == n) ReadInto(file.get(), "/frame_id", H5T_NATIVE_INT64, e.frame_id, n, out);
    for (int cam = 0; cam < 2; ++cam) LoadCamera(file.get(), cam, n, out);
  } else {
    e.qpos.resize(n);
    for (int cam = 0; cam < 2; ++cam) {
      const std::string p = std::string("/observations/images/") + kCameras[cam];
      if (!h5::PathExists(file.get(), p)) AddDefect(out.defects, p + ": missing");
    }
  }
  return out;
}

namespace {

// PNGs of raw RGB frames (lossless), so an Episode always holds encoded images.
void EncodeRawFrames(Loaded& loaded) {
  for (int cam = 0; cam < 2; ++cam) {
    if (loaded.raw_height[cam] == 0) continue;
    auto& frames = cam == 0 ? loaded.episode.wrist : loaded.episode.third;
    for (auto& f : frames) {
      const cv::Mat rgb(loaded.raw_height[cam], loaded.raw_width[cam], CV_8UC3, f.data());
      cv::Mat bgr;
      cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
      std::vector<uint8_t> png;
      cv::imencode(".png", bgr, png);
      f = std::move(png);
    }
    loaded.raw_height[cam] = loaded.raw_width[cam] = 0;
  }
}

// Every reader comes here: a cheap signature check, then HDF5 in a child process.
Loaded Load(std::string_view bytes, bool with_images) {
  if (!HasHdf5Signature(bytes)) {
    Loaded out;
    out.defects.push_back("not an HDF5 file (or its superblock is damaged)");
    return out;
  }
  Loaded loaded = LoadEpisodeIsolated(bytes, with_images);
  EncodeRawFrames(loaded);
  return loaded;
}

// Reads a file for Load(): the whole file, once, at most kMaxEpisodeFileBytes.
Result<std::string> ReadEpisodeBytes(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    return NotFoundError("file does not exist or is not a regular file");
  }
  auto bytes = ReadFileBytes(path, kMaxEpisodeFileBytes);
  if (!bytes.ok()) return bytes.status();
  return bytes;
}

// Value checks on loaded arrays: finite, unit quaternions, gripper range, time order, images.
void CheckValues(Loaded& in) {
  const Episode& e = in.episode;
  auto poses = [&](const std::vector<PoseVector>& v, const char* name) {
    size_t bad = 0;
    for (size_t t = 0; t < v.size(); ++t) {
      const std::string why = PoseDefect(v[t]);
      if (!why.empty() && bad++ < kMaxDefectsPerArray) {
        AddDefect(in.defects, std::string(name) + "[" + std::to_string(t) + "]: " + why);
      }
    }
    if (bad > kMaxDefectsPerArray) {
      AddDefect(in.defects, std::string(name) + ": ... and " +
                                std::to_string(bad - kMaxDefectsPerArray) + " more bad frames");
    }
  };
  poses(e.qpos, "/observations/qpos");
  poses(e.action, "/action");
  size_t bad = 0;
  for (size_t t = 0; t < e.timestamp.size(); ++t) {
    const bool ok =
        std::isfinite(e.timestamp[t]) && (t == 0 || e.timestamp[t] > e.timestamp[t - 1]);
    if (!ok && bad++ < kMaxDefectsPerArray) {
      char buf[160];
      std::snprintf(buf, sizeof buf, "/timestamp[%zu]: not strictly increasing (%.6f after %.6f)",
                    t, e.timestamp[t], t > 0 ? e.timestamp[t - 1] : NAN);
      AddDefect(in.defects, buf);
    }
  }
  for (int cam = 0; cam < 2; ++cam) {
    const auto& frames = cam == 0 ? e.wrist : e.third;
    size_t bad_images = 0;
    for (size_t t = 0; t < frames.size(); ++t) {
      if (frames[t].empty()) continue;  // reported by LoadCamera
      const std::string why = ImageDefect(frames[t]);
      if (!why.empty() && bad_images++ < kMaxDefectsPerArray) {
        AddDefect(in.defects, std::string("/observations/images/") + kCameras[cam] + "[" +
                                  std::to_string(t) + "]: " + why);
      }
    }
    if (bad_images > kMaxDefectsPerArray) {
      AddDefect(in.defects, std::string("/observations/images/") + kCameras[cam] + ": ... and " +
                                std::to_string(bad_images - kMaxDefectsPerArray) +
                                " more bad frames");
    }
  }
}

}  // namespace

Status WriteEpisodeFile(const std::string& path, const Episode& episode) {
  HILUMI_RETURN_IF_ERROR(ValidateEpisode(episode).WithContext(path));
  const std::string partial = path + ".partial";
  {
    h5::Hdf5Session session;
    Handle fcpl(H5Pcreate(H5P_FILE_CREATE), H5Pclose);
    H5Pset_obj_track_times(fcpl.get(), false);
    Handle file(H5Fcreate(partial.c_str(), H5F_ACC_TRUNC, fcpl.get(), H5P_DEFAULT), H5Fclose);
    if (!file.valid()) return UnavailableError(partial + ": cannot create file");
    Status st = WriteBody(file.get(), episode);
    if (st.ok() && !file.Close()) st = InternalError("closing failed (disk full?)");
    if (!st.ok()) {
      std::remove(partial.c_str());
      return st.WithContext(path);
    }
  }
  return CommitFile(partial, path);
}

Result<Episode> ParseEpisode(std::string_view bytes, const std::string& name) {
  Loaded loaded = Load(bytes, /*with_images=*/true);
  if (!loaded.defects.empty()) {
    std::string more = loaded.defects.size() > 1
                           ? " (and " + std::to_string(loaded.defects.size() - 1) +
                                 " more defects; run `hilumi dataset check`)"
                           : "";
    return DataLossError(name + ": " + loaded.defects.front() + more);
  }
  HILUMI_RETURN_IF_ERROR(ValidateEpisode(loaded.episode).WithContext(name));
  return std::move(loaded.episode);
}

Result<Episode> ReadEpisodeFile(const std::string& path) {
  auto bytes = ReadEpisodeBytes(path);
  if (!bytes.ok()) return bytes.status().WithContext(path);
  return ParseEpisode(*bytes, path);
}

Result<EpisodeHeader> ParseEpisodeHeader(std::string_view bytes, const std::string& name) {
  Loaded loaded = Load(bytes, /*with_images=*/false);
  if (!loaded.defects.empty()) return DataLossError(name + ": " + loaded.defects.front());
  return EpisodeHeader{loaded.episode.meta, loaded.episode.qpos.size()};
}

Result<EpisodeHeader> ReadEpisodeHeader(const std::string& path) {
  auto bytes = ReadEpisodeBytes(path);
  if (!bytes.ok()) return bytes.status().WithContext(path);
  return ParseEpisodeHeader(*bytes, path);
}

EpisodeInspection InspectEpisode(std::string_view bytes) {
  Loaded loaded = Load(bytes, /*with_images=*/true);
  EpisodeInspection out;
  if (loaded.header_ok) out.header = EpisodeHeader{loaded.episode.meta, loaded.episode.qpos.size()};
  CheckValues(loaded);
  out.defects = std::move(loaded.defects);
  return out;
}

EpisodeInspection InspectEpisodeFile(const std::string& path) {
  auto bytes = ReadEpisodeBytes(path);
  if (!bytes.ok()) return EpisodeInspection{std::nullopt, {bytes.status().message()}};
  return InspectEpisode(*bytes);
}

std::vector<std::string> FindEpisodeDefects(const std::string& path) {
  return InspectEpisodeFile(path).defects;
}

}  // namespace hilumi::dataset
