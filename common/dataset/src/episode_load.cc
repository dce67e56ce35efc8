// LoadEpisodeInProcess(): every HDF5 call made to read an episode file, and the structural
// checks. The reader program (hilumi-episode-reader) links this and not the image code, so
// it starts without loading OpenCV.
#include <cstring>
#include <optional>
#include <string>
#include <vector>

#include "episode_reader.h"
#include "hdf5_util.h"
#include "hilumi/dataset/hdf5_episode.h"
#include "hilumi/dataset/image.h"

namespace hilumi::dataset {
namespace {

using h5::Handle;
using Loaded = LoadedEpisode;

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
  const std::string name = kCameraNames[cam];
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
  // The action tail is optional (docs/dataset-format.md); when present it is (M, 8) floats.
  size_t tail = 0;
  if (h5::PathExists(file.get(), "/action_tail")) {
    const std::optional<size_t> m =
        ExpectMatrix(file.get(), "/action_tail", H5T_FLOAT, kPoseSize, out);
    if (m && *m > kMaxActionTail) {
      AddDefect(out.defects, "/action_tail: " + std::to_string(*m) + " actions, at most " +
                                 std::to_string(kMaxActionTail));
    } else if (m) {
      tail = *m;
    }
  }
  Episode& e = out.episode;
  out.header_ok = out.defects.empty();
  for (const char* cam : kCameraNames) {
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
    if (tail > 0) LoadPoses(file.get(), "/action_tail", e.action_tail, tail, out);
    for (int cam = 0; cam < 2; ++cam) LoadCamera(file.get(), cam, n, out);
  } else {
    e.qpos.resize(n);
    for (int cam = 0; cam < 2; ++cam) {
      const std::string p = std::string("/observations/images/") + kCameraNames[cam];
      if (!h5::PathExists(file.get(), p)) AddDefect(out.defects, p + ": missing");
    }
  }
  return out;
}

}  // namespace hilumi::dataset
