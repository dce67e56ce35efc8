#include "openpi_protocol.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>

#include "hilumi/inference/observation.h"
#include "msgpack_numpy.h"

namespace hilumi::inference::internal {
namespace {

namespace mn = msgpack_numpy;

// Decodes one camera frame into RGB uint8 HWC bytes of the configured size.
Result<std::string> CameraPixels(const msg::Image& image, const std::string& name,
                                 const OpenpiOptions& options) {
  const std::vector<uint8_t>& bytes = image.data();
  cv::Mat bgr;
  try {
    bgr = cv::imdecode(
        cv::Mat(1, static_cast<int>(bytes.size()), CV_8UC1, const_cast<uint8_t*>(bytes.data())),
        cv::IMREAD_COLOR);
  } catch (const cv::Exception& e) {
    return InvalidArgumentError("observation." + name + ": OpenCV cannot decode its " +
                                image.encoding() + " data: " + e.what());
  }
  if (bgr.empty()) {
    return InvalidArgumentError("observation." + name + ": its " + std::to_string(bytes.size()) +
                                " bytes do not decode as " + image.encoding());
  }
  const cv::Size size(static_cast<int>(options.image_width),
                      static_cast<int>(options.image_height));
  if (bgr.size() != size) {
    const bool shrink = bgr.cols > size.width || bgr.rows > size.height;
    cv::resize(bgr, bgr, size, 0, 0, shrink ? cv::INTER_AREA : cv::INTER_LINEAR);
  }
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);  // a new, continuous matrix
  return std::string(reinterpret_cast<const char*>(rgb.data), rgb.total() * rgb.elemSize());
}

std::string StateBytes(const msg::ActionPose& s) {
  const dataset::PoseVector v = PoseFromMsg(s);
  std::string out(sizeof(v), '\0');
  std::memcpy(out.data(), v.data(), sizeof(v));  // little-endian host: numpy "<f4"
  return out;
}

std::string Describe(const msgpack::object& root) {
  if (root.type != msgpack::type::MAP) return "not a map";
  std::string keys;
  for (uint32_t i = 0; i < root.via.map.size && i < 16; ++i) {
    const msgpack::object& k = root.via.map.ptr[i].key;
    std::string name = "?";
    if (k.type == msgpack::type::STR) name.assign(k.via.str.ptr, k.via.str.size);
    if (k.type == msgpack::type::BIN) name.assign(k.via.bin.ptr, k.via.bin.size);
    keys += (keys.empty() ? "" : ", ") + name;
  }
  return "a map with keys [" + keys + "]";
}

}  // namespace

Result<std::string> EncodeObservation(const msg::PolicyRequest& request,
                                      const OpenpiOptions& options) {
  const msg::Observation& o = request.observation();
  const uint64_t shape[3] = {options.image_height, options.image_width, 3};
  const uint64_t state_shape[1] = {8};
  std::string third, wrist;
  if (!options.image_key.empty()) {
    HILUMI_ASSIGN_OR_RETURN(third, CameraPixels(o.third(), "third", options));
  }
  if (!options.wrist_image_key.empty()) {
    HILUMI_ASSIGN_OR_RETURN(wrist, CameraPixels(o.wrist(), "wrist", options));
  }
  uint32_t entries = 0;
  for (const std::string* key :
       {&options.image_key, &options.wrist_image_key, &options.state_key, &options.prompt_key}) {
    entries += key->empty() ? 0 : 1;
  }
  msgpack::sbuffer buffer(third.size() + wrist.size() + 1024);
  mn::Packer packer(buffer);
  packer.pack_map(entries);
  if (!options.image_key.empty()) {
    mn::PackStr(packer, options.image_key);
    mn::PackNdArray(packer, "|u1", shape, third);
  }
  if (!options.wrist_image_key.empty()) {
    mn::PackStr(packer, options.wrist_image_key);
    mn::PackNdArray(packer, "|u1", shape, wrist);
  }
  if (!options.state_key.empty()) {
    mn::PackStr(packer, options.state_key);
    mn::PackNdArray(packer, "<f4", state_shape, StateBytes(o.state()));
  }
  if (!options.prompt_key.empty()) {
    mn::PackStr(packer, options.prompt_key);
    mn::PackStr(packer, request.prompt());
  }
  return std::string(buffer.data(), buffer.size());
}

Result<ActionMatrix> DecodeActions(std::string_view reply) {
  HILUMI_ASSIGN_OR_RETURN(msgpack::object_handle handle, mn::Unpack(reply));
  const msgpack::object& root = handle.get();
  const msgpack::object* actions = mn::Find(root, "actions");
  if (actions == nullptr) {
    return InternalError("the reply has no 'actions' (it is " + Describe(root) + ")");
  }
  auto array = mn::ReadNdArray(*actions);
  if (!array.ok()) return InternalError("reply 'actions': " + array.status().message());
  if (array->shape.size() != 2) {
    std::string shape;
    for (uint64_t d : array->shape) shape += (shape.empty() ? "" : ", ") + std::to_string(d);
    return InternalError("reply 'actions' has shape (" + shape + "), expected (H, D)");
  }
  auto values = mn::ToDoubles(*array);
  if (!values.ok()) return InternalError("reply 'actions': " + values.status().message());
  ActionMatrix m;
  m.rows = array->shape[0];
  m.cols = array->shape[1];
  m.values = std::move(*values);
  return m;
}

Result<msg::ActionChunk> MapActions(const ActionMatrix& actions, uint32_t chunk_length,
                                    const OpenpiOptions& options, const msg::ActionPose& state) {
  if (actions.rows < chunk_length) {
    return InvalidArgumentError("chunk_length " + std::to_string(chunk_length) +
                                ": the openpi policy returns " + std::to_string(actions.rows) +
                                " actions per call");
  }
  const std::array<uint32_t, 8>& col = options.action_columns;
  const uint32_t widest = *std::max_element(col.begin(), col.end());
  if (widest >= actions.cols) {
    return InvalidArgumentError("action_columns name column " + std::to_string(widest) +
                                ", but the openpi policy returns " + std::to_string(actions.cols) +
                                " values per action");
  }
  const bool delta = options.action_positions == OpenpiPositions::kDelta;
  msg::ActionChunk chunk;
  chunk.actions().resize(chunk_length);
  for (uint32_t k = 0; k < chunk_length; ++k) {
    std::array<double, 8> v;
    for (size_t i = 0; i < v.size(); ++i) {
      v[i] = actions.at(k, col[i]);
      if (!std::isfinite(v[i])) {
        return InternalError("actions[" + std::to_string(k) + "][" + std::to_string(col[i]) +
                             "] is not finite");
      }
    }
    const double norm = std::sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]);
    if (!(norm > 1e-6) || !std::isfinite(norm)) {
      return InternalError("actions[" + std::to_string(k) + "]: quaternion of norm " +
                           std::to_string(norm) + " cannot be normalised");
    }
    msg::ActionPose& p = chunk.actions()[k];
    p.position().x(v[0] + (delta ? state.position().x() : 0.0));
    p.position().y(v[1] + (delta ? state.position().y() : 0.0));
    p.position().z(v[2] + (delta ? state.position().z() : 0.0));
    p.orientation().w(v[3] / norm);
    p.orientation().x(v[4] / norm);
    p.orientation().y(v[5] / norm);
    p.orientation().z(v[6] / norm);
    p.gripper(std::clamp(v[7], 0.0, 1.0));
  }
  return chunk;
}

}  // namespace hilumi::inference::internal
