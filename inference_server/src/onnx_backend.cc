// The onnx backend (contract: hilumi/inference/onnx_backend.h, docs/onnx.md).
//
// Config (all optional):
//   actions: absolute   # or relative: the policy outputs offsets from the state
//   seed: 1             # mixed with each request's frame id into its noise draws
//   max_rows: 64        # batch rows per forward pass (sum of N), 64..4096
//   names:              # the models' tensor names, where they differ from the contract's
//     wrist: wrist
//     third: third
//     state: state
//     noise: noise
//     actions: actions
//     earlier_wrist: earlier_wrist
//     earlier_third: earlier_third
//     earlier_state: earlier_state
//     current_wrist: current_wrist
//     current_third: current_third
//     current_state: current_state
//     advantage: advantage
#include "hilumi/inference/onnx_backend.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <mutex>
#include <numbers>
#include <opencv2/core.hpp>
#include <opencv2/dnn.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <utility>
#include <vector>

#include "backends.h"
#include "hilumi/base/file_util.h"
#include "hilumi/base/sha256.h"
#include "hilumi/config/yaml.h"
#include "hilumi/dataset/image.h"
#include "hilumi/inference/observation.h"
#include "onnx_graph_info.h"

namespace hilumi::inference {
namespace {

using internal::OnnxGraphInfo;
using internal::OnnxTensorInfo;
using internal::OnnxTypeName;

constexpr size_t kMaxModelBytes = (size_t{1} << 31) - 1;  // protobuf's limit for one message
constexpr int kCheckBatch = 2;                            // rows of the load-time pass
constexpr int kPose = 8;                                  // px, py, pz, qw, qx, qy, qz, gripper
constexpr int64_t kMaxNoisePerRow = int64_t{1} << 20;
constexpr double kMinQuaternionNorm = 1e-6;

std::string OneLine(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '\n' || c == '\r') {
      if (!out.empty() && out.back() != ' ') out += ' ';
    } else {
      out += c;
    }
  }
  while (!out.empty() && out.back() == ' ') out.pop_back();
  return out;
}

std::string ShapeOf(const cv::Mat& m) {
  std::string s = "[";
  for (int i = 0; i < m.dims; ++i) s += (i ? "," : "") + std::to_string(m.size[i]);
  return s + "]";
}

// ------------------------------------------------------------------------- noise
// SplitMix64 (a fixed, platform-independent generator) and Box-Muller, so that
// the draws are the same on every machine and in the Python reference of the tests.

constexpr uint64_t kGolden = 0x9e3779b97f4a7c15ULL;

uint64_t Mix(uint64_t x) {
  x += kGolden;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

uint64_t FrameKey(uint64_t seed, const msg::FrameId& id) {
  uint64_t h = seed;
  for (unsigned char c : id.site() + "/" + id.station() + "/" + id.episode()) h = Mix(h ^ c);
  return Mix(h ^ id.frame());
}

// `count` standard normal draws of sample `n` of the request with key `key`.
void NoiseDraws(uint64_t key, uint32_t n, float* out, size_t count) {
  uint64_t state = Mix(key ^ Mix(n));
  auto next = [&state] {
    const uint64_t v = Mix(state);
    state += kGolden;
    return v;
  };
  for (size_t i = 0; i < count; ++i) {
    const double u1 = (static_cast<double>(next() >> 11) + 0.5) * 0x1.0p-53;  // (0, 1)
    const double u2 = static_cast<double>(next() >> 11) * 0x1.0p-53;
    out[i] =
        static_cast<float>(std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * std::numbers::pi * u2));
  }
}

// ------------------------------------------------------------------------- contract

enum class Kind { kImage, kState, kNoise };

struct InputRole {
  std::string name;  // the tensor's name in the model
  Kind kind;
  const char* what;  // "the wrist camera", for messages
};

// An input of a loaded model: its name and the per-row shape it takes.
struct BoundInput {
  std::string name;
  Kind kind;
  std::vector<int> row_dims;  // dims after B: {3, H, W}, {8}, or the noise dims
  size_t per_row = 1;         // product of row_dims
  int height() const { return row_dims[1]; }
  int width() const { return row_dims[2]; }
};

const char* Expected(Kind kind) {
  switch (kind) {
    case Kind::kImage:
      return "float32 [B,3,H,W] with static H and W, RGB in [0, 1]";
    case Kind::kState:
      return "float32 [B,8]: px, py, pz, qw, qx, qy, qz, gripper";
    case Kind::kNoise:
      return "float32 [B,d1,...] with static d1, ...: standard normal noise";
  }
  return "";
}

std::string List(const std::vector<OnnxTensorInfo>& tensors) {
  if (tensors.empty()) return "none";
  std::string s;
  for (const OnnxTensorInfo& t : tensors) {
    s += (s.empty() ? "" : ", ") + t.name + " " + OnnxTypeName(t.elem_type) + " " + t.ShapeText();
  }
  return s;
}

Result<BoundInput> BindInput(const OnnxGraphInfo& graph, const InputRole& role) {
  const OnnxTensorInfo* t = graph.FindInput(role.name);
  if (t == nullptr) {
    return InvalidArgumentError("no input '" + role.name + "' (" + role.what + ", expected " +
                                Expected(role.kind) + "); the model's inputs are " +
                                List(graph.inputs) +
                                " (a different name can be set in the backend's names: config)");
  }
  const std::string head = "input '" + role.name + "' (" + role.what + ")";
  if (t->elem_type != internal::kOnnxFloat) {
    return InvalidArgumentError(head + " is " + OnnxTypeName(t->elem_type) + ", expected float32");
  }
  const std::vector<int64_t>& d = t->dims;
  bool ok = t->has_shape;
  switch (role.kind) {
    case Kind::kImage:
      ok = ok && d.size() == 4 && d[1] == 3 && d[2] > 0 && d[3] > 0 &&
           d[2] <= dataset::kMaxImageSide && d[3] <= dataset::kMaxImageSide;
      break;
    case Kind::kState:
      ok = ok && d.size() == 2 && d[1] == kPose;
      break;
    case Kind::kNoise: {
      ok = ok && d.size() >= 2;
      int64_t total = 1;
      for (size_t i = 1; ok && i < d.size(); ++i) {
        ok = d[i] > 0 && (total *= d[i]) <= kMaxNoisePerRow;
      }
      break;
    }
  }
  if (!ok) {
    return InvalidArgumentError(head + " has shape " + t->ShapeText() + ", expected " +
                                Expected(role.kind));
  }
  BoundInput in{role.name, role.kind, {}, 1};
  for (size_t i = 1; i < d.size(); ++i) {
    in.row_dims.push_back(static_cast<int>(d[i]));
    in.per_row *= static_cast<size_t>(d[i]);
  }
  return in;
}

// A model file checked against the contract and imported by OpenCV.
struct LoadedNet {
  std::string where;  // "model v1 (/path/policy.onnx)"
  cv::dnn::Net net;
  std::vector<BoundInput> inputs;  // in the order of the roles given to LoadNet
  std::string output;
};

Result<LoadedNet> LoadNet(const ModelSpec& spec, const char* kind,
                          const std::vector<InputRole>& roles, const std::string& output,
                          const char* output_expected) {
  LoadedNet loaded;
  loaded.where = "model " + spec.version + " (" + spec.uri + ")";
  auto fail = [&loaded](const Status& s) { return s.WithContext(loaded.where); };
  auto bytes = ReadFileBytes(spec.uri, kMaxModelBytes);
  if (!bytes.ok()) return fail(bytes.status());
  if (!spec.sha256.empty()) {
    const std::string actual = Sha256Hex(*bytes);
    if (actual != spec.sha256) {
      return DataLossError(loaded.where + ": SHA-256 " + actual + ", the announcement says " +
                           spec.sha256);
    }
  }
  auto graph = internal::ReadOnnxGraphInfo(*bytes);
  if (!graph.ok()) return fail(graph.status());

  const std::string contract = std::string(kind) + " model contract (docs/onnx.md)";
  for (const InputRole& role : roles) {
    auto in = BindInput(*graph, role);
    if (!in.ok()) return fail(in.status().WithContext(contract));
    loaded.inputs.push_back(std::move(*in));
  }
  for (const OnnxTensorInfo& t : graph->inputs) {
    const bool known = std::any_of(roles.begin(), roles.end(),
                                   [&t](const InputRole& r) { return r.name == t.name; });
    if (!known) {
      std::string names;
      for (const InputRole& r : roles) names += (names.empty() ? "" : ", ") + r.name;
      return fail(InvalidArgumentError("input '" + t.name + "' " + t.ShapeText() +
                                       " is not one of the contract's inputs (" + names + ")")
                      .WithContext(contract));
    }
  }
  const OnnxTensorInfo* out = graph->FindOutput(output);
  if (out == nullptr) {
    return fail(InvalidArgumentError("no output '" + output + "' (expected " + output_expected +
                                     "); the model's outputs are " + List(graph->outputs))
                    .WithContext(contract));
  }
  if (out->elem_type != internal::kOnnxFloat && out->elem_type != 0) {  // 0: type not declared
    return fail(InvalidArgumentError("output '" + output + "' is " + OnnxTypeName(out->elem_type) +
                                     ", expected float32")
                    .WithContext(contract));
  }
  loaded.output = output;
  try {
    loaded.net = cv::dnn::readNetFromONNX(bytes->data(), bytes->size());
  } catch (const cv::Exception& e) {
    // OpenCV 4.6 infers shapes at import; a symbolic batch axis breaks that for some ops
    // (Concat of a pooled feature with another input, for one).
    const bool symbolic_batch =
        std::any_of(graph->inputs.begin(), graph->inputs.end(),
                    [](const OnnxTensorInfo& t) { return !t.dims.empty() && t.dims[0] < 0; });
    return fail(InvalidArgumentError(
        "OpenCV " CV_VERSION " cannot import it (opset " + std::to_string(graph->opset) +
        "): " + OneLine(e.what()) +
        (symbolic_batch ? " (its batch axis is symbolic: export it with batch 1, which OpenCV "
                          "runs at any batch size, docs/onnx.md)"
                        : "")));
  }
  if (loaded.net.empty()) {
    return fail(InvalidArgumentError("OpenCV " CV_VERSION " imported an empty network"));
  }
  loaded.net.setPreferableBackend(cv::dnn::DNN_BACKEND_OPENCV);
  loaded.net.setPreferableTarget(cv::dnn::DNN_TARGET_CPU);
  return loaded;
}

// A [rows, row_dims...] float blob for `in`, zero-filled.
cv::Mat MakeBlob(const BoundInput& in, int rows) {
  std::vector<int> sizes = {rows};
  sizes.insert(sizes.end(), in.row_dims.begin(), in.row_dims.end());
  return cv::Mat(static_cast<int>(sizes.size()), sizes.data(), CV_32F, cv::Scalar(0));
}

float* Row(cv::Mat& blob, const BoundInput& in, int row) {
  return blob.ptr<float>() + static_cast<size_t>(row) * in.per_row;
}

// Runs one pass; the output is a continuous copy. Throws what OpenCV throws.
cv::Mat Forward(LoadedNet& loaded, std::vector<cv::Mat>& blobs) {
  for (size_t i = 0; i < loaded.inputs.size(); ++i) {
    loaded.net.setInput(blobs[i], loaded.inputs[i].name);
  }
  return loaded.net.forward(loaded.output).clone();
}

Result<cv::Mat> CheckPass(LoadedNet& loaded, std::vector<cv::Mat>& blobs) {
  try {
    return Forward(loaded, blobs);
  } catch (const cv::Exception& e) {
    return InvalidArgumentError(loaded.where + ": a forward pass at batch " +
                                std::to_string(kCheckBatch) +
                                " fails in OpenCV: " + OneLine(e.what()) +
                                " (is the batch axis free, e.g. no Reshape to a fixed batch?)");
  }
}

// `image` decoded, resized to the input's H x W, as RGB planes in [0, 1].
Result<std::vector<float>> Planes(const msg::Image& image, const BoundInput& in,
                                  const std::string& what) {
  auto decoded = dataset::DecodeImage(image.data());
  if (!decoded.ok()) {
    return InvalidArgumentError(what + " image (" + std::to_string(image.data().size()) +
                                " bytes): " + decoded.status().message());
  }
  if (!decoded->warning.empty()) {
    return InvalidArgumentError(what + " image: corrupt, libjpeg warns: " + decoded->warning);
  }
  cv::Mat bgr = decoded->bgr;
  if (bgr.cols != in.width() || bgr.rows != in.height()) {
    const bool shrink = bgr.cols >= in.width() && bgr.rows >= in.height();
    cv::Mat resized;
    cv::resize(bgr, resized, cv::Size(in.width(), in.height()), 0, 0,
               shrink ? cv::INTER_AREA : cv::INTER_LINEAR);
    bgr = resized;
  }
  const size_t plane = static_cast<size_t>(in.width()) * in.height();
  std::vector<float> out(3 * plane);
  for (int y = 0; y < bgr.rows; ++y) {
    const cv::Vec3b* px = bgr.ptr<cv::Vec3b>(y);
    for (int x = 0; x < bgr.cols; ++x) {
      const size_t at = static_cast<size_t>(y) * bgr.cols + x;
      for (int c = 0; c < 3; ++c) out[c * plane + at] = px[x][2 - c] / 255.0f;  // BGR -> RGB
    }
  }
  return out;
}

void StateRow(const msg::ActionPose& p, float* out) {
  const dataset::PoseVector v = PoseFromMsg(p);
  std::copy(v.begin(), v.end(), out);
}

// The dummy rows of the load-time pass: black frames, identity pose, gripper half open.
std::vector<cv::Mat> CheckBlobs(const std::vector<BoundInput>& inputs) {
  std::vector<cv::Mat> blobs;
  for (const BoundInput& in : inputs) {
    blobs.push_back(MakeBlob(in, kCheckBatch));
    if (in.kind != Kind::kState) continue;
    for (int r = 0; r < kCheckBatch; ++r) {
      float* row = Row(blobs.back(), in, r);
      row[3] = 1.0f;
      row[7] = 0.5f;
    }
  }
  return blobs;
}

struct Counters {
  std::atomic<uint64_t> calls{0};
  std::atomic<uint64_t> forward_passes{0};
  std::atomic<uint64_t> rows{0};
  OnnxStats Read() const { return {calls.load(), forward_passes.load(), rows.load()}; }
};

}  // namespace

// ------------------------------------------------------------------------- policy

struct OnnxPolicyModel::Impl {
  OnnxOptions options;
  LoadedNet loaded;  // inputs: wrist, third, state, noise
  uint32_t chunk_length = 0;
  std::mutex mutex;  // one forward pass at a time on `loaded.net`
  Counters counters;

  // One request, decoded and ready to fill its rows.
  struct Pending {
    size_t index;  // in the batch
    const msg::PolicyRequest* request;
    std::vector<float> wrist, third;
    float state[kPose];
  };

  Result<Pending> Prepare(size_t index, const msg::PolicyRequest& r) const;
  void RunPass(std::span<const Pending> group,
               std::vector<Result<std::vector<msg::ActionChunk>>>& out);
  Result<std::vector<msg::ActionChunk>> Chunks(const Pending& p, const float* rows) const;
};

Result<OnnxPolicyModel::Impl::Pending> OnnxPolicyModel::Impl::Prepare(
    size_t index, const msg::PolicyRequest& r) const {
  if (r.chunk_length() > chunk_length) {
    return InvalidArgumentError("chunk_length " + std::to_string(r.chunk_length()) +
                                ": this policy produces chunks of " + std::to_string(chunk_length));
  }
  if (r.num_samples() < 1 || r.num_samples() > options.max_rows) {
    return InvalidArgumentError("num_samples " + std::to_string(r.num_samples()) +
                                " is not in 1..the backend's max_rows " +
                                std::to_string(options.max_rows));
  }
  Pending p{index, &r, {}, {}, {}};
  auto wrist = Planes(r.observation().wrist(), loaded.inputs[0], "observation.wrist");
  if (!wrist.ok()) return wrist.status();
  auto third = Planes(r.observation().third(), loaded.inputs[1], "observation.third");
  if (!third.ok()) return third.status();
  p.wrist = std::move(*wrist);
  p.third = std::move(*third);
  StateRow(r.observation().state(), p.state);
  return p;
}

namespace {

Result<msg::ActionPose> ToPose(const float* v, const float* state, bool relative) {
  for (int e = 0; e < kPose; ++e) {
    if (!std::isfinite(v[e])) {
      return InternalError("model output element " + std::to_string(e) + " is " +
                           std::to_string(v[e]) + ", not a finite number");
    }
  }
  double q[4] = {v[3], v[4], v[5], v[6]};
  const double norm = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  if (!(norm >= kMinQuaternionNorm)) {
    return InternalError("model output quaternion has norm " + std::to_string(norm) +
                         ", too short to normalise");
  }
  for (double& c : q) c /= norm;
  double p[3] = {v[0], v[1], v[2]};
  if (relative) {
    for (int i = 0; i < 3; ++i) p[i] += state[i];
    const double s[4] = {state[3], state[4], state[5], state[6]};
    const double m[4] = {q[0] * s[0] - q[1] * s[1] - q[2] * s[2] - q[3] * s[3],
                         q[0] * s[1] + q[1] * s[0] + q[2] * s[3] - q[3] * s[2],
                         q[0] * s[2] - q[1] * s[3] + q[2] * s[0] + q[3] * s[1],
                         q[0] * s[3] + q[1] * s[2] - q[2] * s[1] + q[3] * s[0]};
    const double mn = std::sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2] + m[3] * m[3]);
    for (int i = 0; i < 4; ++i) q[i] = m[i] / mn;
  }
  msg::ActionPose pose;
  pose.position().x(p[0]);
  pose.position().y(p[1]);
  pose.position().z(p[2]);
  pose.orientation().w(q[0]);
  pose.orientation().x(q[1]);
  pose.orientation().y(q[2]);
  pose.orientation().z(q[3]);
  pose.gripper(std::clamp(static_cast<double>(v[7]), 0.0, 1.0));
  return pose;
}

}  // namespace

Result<std::vector<msg::ActionChunk>> OnnxPolicyModel::Impl::Chunks(const Pending& p,
                                                                    const float* rows) const {
  const msg::PolicyRequest& r = *p.request;
  const bool relative = options.actions == OnnxOptions::Actions::kRelative;
  std::vector<msg::ActionChunk> chunks(r.num_samples());
  for (uint32_t n = 0; n < r.num_samples(); ++n) {
    chunks[n].actions().reserve(r.chunk_length());
    for (uint32_t k = 0; k < r.chunk_length(); ++k) {
      const float* v = rows + (static_cast<size_t>(n) * chunk_length + k) * kPose;
      auto pose = ToPose(v, p.state, relative);
      if (!pose.ok()) {
        return pose.status().WithContext(loaded.where + ": sample " + std::to_string(n) +
                                         ", action " + std::to_string(k));
      }
      chunks[n].actions().push_back(std::move(*pose));
    }
  }
  return chunks;
}

void OnnxPolicyModel::Impl::RunPass(std::span<const Pending> group,
                                    std::vector<Result<std::vector<msg::ActionChunk>>>& out) {
  int rows = 0;
  for (const Pending& p : group) rows += static_cast<int>(p.request->num_samples());
  const BoundInput& noise = loaded.inputs[3];
  std::vector<cv::Mat> blobs;
  for (const BoundInput& in : loaded.inputs) blobs.push_back(MakeBlob(in, rows));
  int row = 0;
  for (const Pending& p : group) {
    const uint64_t key = FrameKey(options.seed, p.request->observation().id());
    for (uint32_t n = 0; n < p.request->num_samples(); ++n, ++row) {
      std::memcpy(Row(blobs[0], loaded.inputs[0], row), p.wrist.data(),
                  p.wrist.size() * sizeof(float));
      std::memcpy(Row(blobs[1], loaded.inputs[1], row), p.third.data(),
                  p.third.size() * sizeof(float));
      std::memcpy(Row(blobs[2], loaded.inputs[2], row), p.state, sizeof p.state);
      NoiseDraws(key, n, Row(blobs[3], noise, row), noise.per_row);
    }
  }
  cv::Mat actions;
  Status failure;
  try {
    actions = Forward(loaded, blobs);
  } catch (const std::exception& e) {
    failure = InternalError(loaded.where + ": forward pass of " + std::to_string(rows) +
                            " rows failed: " + OneLine(e.what()));
  }
  counters.forward_passes++;
  counters.rows += static_cast<uint64_t>(rows);
  if (failure.ok() &&
      (actions.dims != 3 || actions.size[0] != rows ||
       actions.size[1] != static_cast<int>(chunk_length) || actions.size[2] != kPose)) {
    failure = InternalError(loaded.where + ": output '" + loaded.output + "' has shape " +
                            ShapeOf(actions) + " for " + std::to_string(rows) +
                            " rows, the load check saw [B," + std::to_string(chunk_length) + ",8]");
  }
  row = 0;
  for (const Pending& p : group) {
    if (failure.ok()) {
      const float* first = actions.ptr<float>() + static_cast<size_t>(row) * chunk_length * kPose;
      out[p.index] = Chunks(p, first);
    } else {
      out[p.index] = failure;
    }
    row += static_cast<int>(p.request->num_samples());
  }
}

OnnxPolicyModel::OnnxPolicyModel(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
OnnxPolicyModel::~OnnxPolicyModel() = default;

Result<std::unique_ptr<OnnxPolicyModel>> OnnxPolicyModel::Load(const ModelSpec& spec,
                                                               const OnnxOptions& options) {
  const OnnxNames& names = options.names;
  auto loaded =
      LoadNet(spec, "policy",
              {{names.wrist, Kind::kImage, "the wrist camera"},
               {names.third, Kind::kImage, "the third-person camera"},
               {names.state, Kind::kState, "the gripper state"},
               {names.noise, Kind::kNoise, "the noise the N samples differ in"}},
              names.actions, "float32 [B,T,8]: T poses px, py, pz, qw, qx, qy, qz, gripper");
  if (!loaded.ok()) return loaded.status();
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  impl->loaded = std::move(*loaded);
  std::vector<cv::Mat> blobs = CheckBlobs(impl->loaded.inputs);
  auto actions = CheckPass(impl->loaded, blobs);
  if (!actions.ok()) return actions.status();
  if (actions->dims != 3 || actions->size[0] != kCheckBatch || actions->size[1] < 1 ||
      actions->size[2] != kPose) {
    return InvalidArgumentError(
        impl->loaded.where + ": policy model contract (docs/onnx.md): output '" +
        impl->loaded.output + "' of a batch of " + std::to_string(kCheckBatch) + " has shape " +
        ShapeOf(*actions) + ", expected [" + std::to_string(kCheckBatch) + ",T,8]");
  }
  impl->chunk_length = static_cast<uint32_t>(actions->size[1]);
  return std::unique_ptr<OnnxPolicyModel>(new OnnxPolicyModel(std::move(impl)));
}

std::vector<Result<std::vector<msg::ActionChunk>>> OnnxPolicyModel::Sample(
    std::span<const msg::PolicyRequest* const> batch) {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  impl_->counters.calls++;
  std::vector<Result<std::vector<msg::ActionChunk>>> out(
      batch.size(), InternalError("onnx backend: request not run"));
  std::vector<Impl::Pending> pending;
  for (size_t i = 0; i < batch.size(); ++i) {
    auto p = impl_->Prepare(i, *batch[i]);
    if (p.ok()) {
      pending.push_back(std::move(*p));
    } else {
      out[i] = p.status();
    }
  }
  // Greedy groups of whole requests, at most max_rows rows each.
  size_t begin = 0;
  uint64_t rows = 0;
  for (size_t i = 0; i <= pending.size(); ++i) {
    const uint64_t n = i < pending.size() ? pending[i].request->num_samples() : 0;
    if (i == pending.size() || rows + n > impl_->options.max_rows) {
      if (i > begin) {
        impl_->RunPass(std::span<const Impl::Pending>(pending).subspan(begin, i - begin), out);
      }
      begin = i;
      rows = 0;
    }
    rows += n;
  }
  return out;
}

uint32_t OnnxPolicyModel::chunk_length() const { return impl_->chunk_length; }
OnnxStats OnnxPolicyModel::stats() const { return impl_->counters.Read(); }

// ------------------------------------------------------------------------- advantage

struct OnnxAdvantageScorer::Impl {
  OnnxOptions options;
  LoadedNet loaded;  // inputs: earlier wrist, third, state, current wrist, third, state
  std::mutex mutex;  // one forward pass at a time on `loaded.net`
  Counters counters;

  struct Pending {
    size_t index;
    std::vector<float> images[4];  // earlier wrist, earlier third, current wrist, current third
    float states[2][kPose];        // earlier, current
  };

  Result<Pending> Prepare(size_t index, const msg::AdvantageRequest& r) const;
  void RunPass(std::span<const Pending> group, std::vector<Result<double>>& out);
};

Result<OnnxAdvantageScorer::Impl::Pending> OnnxAdvantageScorer::Impl::Prepare(
    size_t index, const msg::AdvantageRequest& r) const {
  Pending p{index, {}, {}};
  const msg::Observation* obs[2] = {&r.earlier(), &r.current()};
  const char* when[2] = {"earlier", "current"};
  for (int i = 0; i < 2; ++i) {
    auto wrist = Planes(obs[i]->wrist(), loaded.inputs[3 * i], std::string(when[i]) + ".wrist");
    if (!wrist.ok()) return wrist.status();
    auto third = Planes(obs[i]->third(), loaded.inputs[3 * i + 1], std::string(when[i]) + ".third");
    if (!third.ok()) return third.status();
    p.images[2 * i] = std::move(*wrist);
    p.images[2 * i + 1] = std::move(*third);
    StateRow(obs[i]->state(), p.states[i]);
  }
  return p;
}

void OnnxAdvantageScorer::Impl::RunPass(std::span<const Pending> group,
                                        std::vector<Result<double>>& out) {
  const int rows = static_cast<int>(group.size());
  std::vector<cv::Mat> blobs;
  for (const BoundInput& in : loaded.inputs) blobs.push_back(MakeBlob(in, rows));
  for (int r = 0; r < rows; ++r) {
    const Pending& p = group[r];
    for (int i = 0; i < 2; ++i) {
      for (int cam = 0; cam < 2; ++cam) {
        const std::vector<float>& planes = p.images[2 * i + cam];
        std::memcpy(Row(blobs[3 * i + cam], loaded.inputs[3 * i + cam], r), planes.data(),
                    planes.size() * sizeof(float));
      }
      std::memcpy(Row(blobs[3 * i + 2], loaded.inputs[3 * i + 2], r), p.states[i],
                  sizeof p.states[i]);
    }
  }
  cv::Mat scores;
  Status failure;
  try {
    scores = Forward(loaded, blobs);
  } catch (const std::exception& e) {
    failure = InternalError(loaded.where + ": forward pass of " + std::to_string(rows) +
                            " rows failed: " + OneLine(e.what()));
  }
  counters.forward_passes++;
  counters.rows += static_cast<uint64_t>(rows);
  if (failure.ok() && (scores.total() != static_cast<size_t>(rows) || scores.size[0] != rows)) {
    failure = InternalError(loaded.where + ": output '" + loaded.output + "' has shape " +
                            ShapeOf(scores) + " for " + std::to_string(rows) + " rows");
  }
  for (int r = 0; r < rows; ++r) {
    if (!failure.ok()) {
      out[group[r].index] = failure;
      continue;
    }
    const float v = scores.ptr<float>()[r];
    if (std::isfinite(v)) {
      out[group[r].index] = static_cast<double>(v);
    } else {
      out[group[r].index] = InternalError(loaded.where + ": advantage output is " +
                                          std::to_string(v) + ", not a finite number");
    }
  }
}

OnnxAdvantageScorer::OnnxAdvantageScorer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
OnnxAdvantageScorer::~OnnxAdvantageScorer() = default;

Result<std::unique_ptr<OnnxAdvantageScorer>> OnnxAdvantageScorer::Load(const ModelSpec& spec,
                                                                       const OnnxOptions& options) {
  const OnnxNames& names = options.names;
  auto loaded = LoadNet(spec, "advantage",
                        {{names.earlier_wrist, Kind::kImage, "o_{t-K}'s wrist camera"},
                         {names.earlier_third, Kind::kImage, "o_{t-K}'s third-person camera"},
                         {names.earlier_state, Kind::kState, "o_{t-K}'s gripper state"},
                         {names.current_wrist, Kind::kImage, "o_t's wrist camera"},
                         {names.current_third, Kind::kImage, "o_t's third-person camera"},
                         {names.current_state, Kind::kState, "o_t's gripper state"}},
                        names.advantage, "float32 [B,1]: the predicted progress");
  if (!loaded.ok()) return loaded.status();
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  impl->loaded = std::move(*loaded);
  std::vector<cv::Mat> blobs = CheckBlobs(impl->loaded.inputs);
  auto scores = CheckPass(impl->loaded, blobs);
  if (!scores.ok()) return scores.status();
  if (scores->total() != static_cast<size_t>(kCheckBatch) || scores->size[0] != kCheckBatch) {
    return InvalidArgumentError(
        impl->loaded.where + ": advantage model contract (docs/onnx.md): output '" +
        impl->loaded.output + "' of a batch of " + std::to_string(kCheckBatch) + " has shape " +
        ShapeOf(*scores) + ", expected [" + std::to_string(kCheckBatch) + ",1]");
  }
  return std::unique_ptr<OnnxAdvantageScorer>(new OnnxAdvantageScorer(std::move(impl)));
}

std::vector<Result<double>> OnnxAdvantageScorer::Score(
    std::span<const msg::AdvantageRequest* const> batch) {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  impl_->counters.calls++;
  std::vector<Result<double>> out(batch.size(), InternalError("onnx backend: request not run"));
  std::vector<Impl::Pending> pending;
  for (size_t i = 0; i < batch.size(); ++i) {
    auto p = impl_->Prepare(i, *batch[i]);
    if (p.ok()) {
      pending.push_back(std::move(*p));
    } else {
      out[i] = p.status();
    }
  }
  const std::span<const Impl::Pending> all(pending);
  for (size_t begin = 0; begin < all.size(); begin += impl_->options.max_rows) {
    impl_->RunPass(
        all.subspan(begin, std::min<size_t>(impl_->options.max_rows, all.size() - begin)), out);
  }
  return out;
}

OnnxStats OnnxAdvantageScorer::stats() const { return impl_->counters.Read(); }

// ------------------------------------------------------------------------- backend

namespace internal {
namespace {

class OnnxBackend final : public Backend {
 public:
  explicit OnnxBackend(OnnxOptions options) : options_(std::move(options)) {}
  std::string name() const override { return "onnx"; }
  Result<std::unique_ptr<PolicyModel>> LoadPolicy(const ModelSpec& spec) override {
    auto model = OnnxPolicyModel::Load(spec, options_);
    if (!model.ok()) return model.status();
    return std::unique_ptr<PolicyModel>(std::move(*model));
  }
  Result<std::unique_ptr<AdvantageScorer>> LoadAdvantage(const ModelSpec& spec) override {
    auto model = OnnxAdvantageScorer::Load(spec, options_);
    if (!model.ok()) return model.status();
    return std::unique_ptr<AdvantageScorer>(std::move(*model));
  }

 private:
  OnnxOptions options_;
};

Status ReadNames(const YAML::Node& node, const std::string& where, OnnxNames* names) {
  HILUMI_RETURN_IF_ERROR(config::OnlyKeys(
      node, where,
      {"wrist", "third", "state", "noise", "actions", "earlier_wrist", "earlier_third",
       "earlier_state", "current_wrist", "current_third", "current_state", "advantage"}));
  std::pair<const char*, std::string*> fields[] = {{"wrist", &names->wrist},
                                                   {"third", &names->third},
                                                   {"state", &names->state},
                                                   {"noise", &names->noise},
                                                   {"actions", &names->actions},
                                                   {"earlier_wrist", &names->earlier_wrist},
                                                   {"earlier_third", &names->earlier_third},
                                                   {"earlier_state", &names->earlier_state},
                                                   {"current_wrist", &names->current_wrist},
                                                   {"current_third", &names->current_third},
                                                   {"current_state", &names->current_state},
                                                   {"advantage", &names->advantage}};
  for (auto& [key, value] : fields) {
    HILUMI_RETURN_IF_ERROR(config::Get(node, key, value, where));
    if (value->empty()) {
      return InvalidArgumentError(config::FieldName(node, where, key) + " must not be empty");
    }
  }
  return Status::Ok();
}

}  // namespace

Result<std::unique_ptr<Backend>> CreateOnnxBackend(const YAML::Node& config) {
  const std::string where = "backend (onnx)";
  HILUMI_RETURN_IF_ERROR(config::OnlyKeys(config, where, {"actions", "seed", "max_rows", "names"}));
  OnnxOptions o;
  std::string actions = "absolute";
  HILUMI_RETURN_IF_ERROR(config::Get(config, "actions", &actions, where));
  if (actions == "absolute") {
    o.actions = OnnxOptions::Actions::kAbsolute;
  } else if (actions == "relative") {
    o.actions = OnnxOptions::Actions::kRelative;
  } else {
    return InvalidArgumentError(config::FieldName(config, where, "actions") +
                                " must be absolute or relative, got '" + actions + "'");
  }
  HILUMI_RETURN_IF_ERROR(config::Get(config, "seed", &o.seed, where));
  HILUMI_RETURN_IF_ERROR(config::Get(config, "max_rows", &o.max_rows, where));
  if (o.max_rows < kMaxSamples || o.max_rows > 4096) {
    return InvalidArgumentError(
        config::FieldName(config, where, "max_rows") + " must be " + std::to_string(kMaxSamples) +
        "..4096 (a request's N samples always share one pass), got " + std::to_string(o.max_rows));
  }
  if (config && config.IsMap() && config["names"]) {
    HILUMI_RETURN_IF_ERROR(ReadNames(config["names"], where + ".names", &o.names));
  }
  return std::unique_ptr<Backend>(new OnnxBackend(std::move(o)));
}

}  // namespace internal
}  // namespace hilumi::inference
