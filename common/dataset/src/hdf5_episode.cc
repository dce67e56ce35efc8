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
  // Only when there is one: a file without a tail has no /action_tail at all.
  if (!e.action_tail.empty()) {
    HILUMI_RETURN_IF_ERROR(WritePoses(file, "action_tail", e.action_tail));
  }
  HILUMI_RETURN_IF_ERROR(h5::WriteDataset(file, "timestamp", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE,
                                          {e.timestamp.size()}, e.timestamp.data()));
  return h5::WriteDataset(file, "frame_id", H5T_STD_I64LE, H5T_NATIVE_INT64, {e.frame_id.size()},
                          e.frame_id.data());
}

using Loaded = LoadedEpisode;

// True if an HDF5 superblock signature sits where HDF5 looks for one: at byte 0, 512, 1024, ...
bool HasHdf5Signature(std::string_view bytes) {
  static constexpr char kSignature[8] = {'\x89', 'H', 'D', 'F', '\r', '\n', '\x1a', '\n'};
  for (size_t at = 0; at + 8 <= bytes.size(); at = at == 0 ? 512 : 2 * at) {
    if (bytes.compare(at, 8, std::string_view(kSignature, 8)) == 0) return true;
  }
  return false;
}

}  // namespace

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
  poses(e.action_tail, "/action_tail");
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
        AddDefect(in.defects, std::string("/observations/images/") + kCameraNames[cam] + "[" +
                                  std::to_string(t) + "]: " + why);
      }
    }
    if (bad_images > kMaxDefectsPerArray) {
      AddDefect(in.defects, std::string("/observations/images/") + kCameraNames[cam] +
                                ": ... and " + std::to_string(bad_images - kMaxDefectsPerArray) +
                                " more bad frames");
    }
  }
}

}  // namespace

// The file is built in memory (HDF5's core driver, no backing store) and written out by
// WriteFileAtomically: HDF5 itself never writes to the disk. A disk that fills up is then
// an ordinary write error here, and HDF5 is not left holding a file it could not flush
// (the Debian 1.10 library crashes at exit closing such a file).
Status WriteEpisodeFile(const std::string& path, const Episode& episode) {
  HILUMI_RETURN_IF_ERROR(ValidateEpisode(episode).WithContext(path));
  std::string image;
  {
    h5::Hdf5Session session;
    Handle fcpl(H5Pcreate(H5P_FILE_CREATE), H5Pclose);
    H5Pset_obj_track_times(fcpl.get(), false);
    Handle fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
    if (H5Pset_fapl_core(fapl.get(), size_t{1} << 20, /*backing_store=*/false) < 0) {
      return InternalError(path + ": cannot set up an in-memory HDF5 file");
    }
    Handle file(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl.get(), fapl.get()), H5Fclose);
    if (!file.valid()) return UnavailableError(path + ": cannot create an HDF5 file");
    HILUMI_RETURN_IF_ERROR(WriteBody(file.get(), episode).WithContext(path));
    if (H5Fflush(file.get(), H5F_SCOPE_GLOBAL) < 0) {
      return InternalError(path + ": cannot flush the in-memory HDF5 file");
    }
    const ssize_t size = H5Fget_file_image(file.get(), nullptr, 0);
    if (size <= 0) return InternalError(path + ": cannot take the HDF5 file image");
    image.resize(static_cast<size_t>(size));
    if (H5Fget_file_image(file.get(), image.data(), image.size()) != size) {
      return InternalError(path + ": cannot copy the HDF5 file image");
    }
    if (!file.Close()) return InternalError(path + ": closing the in-memory HDF5 file failed");
  }
  return WriteFileAtomically(path, image);
}

Result<Episode> ParseEpisode(std::string_view bytes, const std::string& name) {
  Loaded loaded = Load(bytes, /*with_images=*/true);
  if (loaded.reader_failed) return UnavailableError(name + ": " + loaded.defects.front());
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
  if (loaded.reader_failed) return UnavailableError(name + ": " + loaded.defects.front());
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
  out.reader_failed = loaded.reader_failed;
  if (!loaded.reader_failed) CheckValues(loaded);
  out.defects = std::move(loaded.defects);
  return out;
}

EpisodeInspection InspectEpisodeFile(const std::string& path) {
  auto bytes = ReadEpisodeBytes(path);
  if (!bytes.ok()) {
    EpisodeInspection out{std::nullopt, {bytes.status().message()}};
    // Missing, a directory or too large is the file's doing; an I/O or resource error
    // (EIO, EMFILE, ENOMEM, ...) while reading it is not.
    const StatusCode code = bytes.status().code();
    out.reader_failed = code != StatusCode::kNotFound && code != StatusCode::kInvalidArgument;
    return out;
  }
  return InspectEpisode(*bytes);
}

std::vector<std::string> FindEpisodeDefects(const std::string& path) {
  return InspectEpisodeFile(path).defects;
}

}  // namespace hilumi::dataset
