// The onnx backend: a lab's own policy and advantage models, exported to ONNX
// and run on the CPU by OpenCV 4.6's DNN module (cv::dnn::readNetFromONNX).
// A version's uri is the path of its .onnx file; its sha256, when given, must
// match the file (the bytes hashed are the bytes loaded). docs/onnx.md is the
// lab-facing version of this contract, with export recipes.
//
// Model contract. Tensor names are the defaults (OnnxNames renames them); B is
// the batch axis, declared 1 or symbolic (the backend runs any B), every other
// dimension must be static in the file.
//   policy    inputs   wrist    float32 [B, 3, H, W]  wrist camera, RGB, values in [0, 1]
//                      third    float32 [B, 3, H, W]  third-person camera, the same
//                      state    float32 [B, 8]        px, py, pz (m), qw, qx, qy, qz, gripper
//                      noise    float32 [B, d1, ...]  i.i.d. standard normal draws
//             output   actions  float32 [B, T, 8]     T poses laid out like the state
//   advantage inputs   earlier_wrist, earlier_third, earlier_state   o_{t-K}, as above
//                      current_wrist, current_third, current_state   o_t
//             output   advantage float32 [B, 1] (or [B])            f(o_{t-K}, o_t)
// H and W are read from the model (each camera input its own); frames of
// another size are resized with cv::resize (INTER_AREA to shrink, INTER_LINEAR
// to grow). The prompt is not a model input: OpenCV DNN has no string tensors,
// so a model serves one instruction (and the policy always the positive tag).
//
// Load checks every input and output name, type and shape against the
// contract (INVALID_ARGUMENT naming what was expected and listing what the
// model declares), then runs one forward pass at batch 2 to check the output
// shapes; T is the model's chunk length. A file that is not ONNX is DATA_LOSS,
// a missing one NOT_FOUND.
//
// Sampling: the N chunks of a request are N rows of the batch, each row with
// its own noise draw, so a micro-batch of requests runs as one forward pass of
// sum(N) rows (several passes only beyond max_rows; a request's samples are
// never split). The noise of sample n is a fixed function of (seed, the
// request's FrameId, n), so a repeated request gets the same samples. A
// request asks for T' <= T actions and gets the first T'.
//
// Outputs: the policy's quaternions are normalised and its grippers clamped to
// [0, 1]; kRelative adds the state's position and composes the rotation
// q = q_model * q_state (task frame). A non-finite output, or a quaternion too
// short to normalise, is INTERNAL for that request only. A frame that does not
// decode, or decodes only with libjpeg's corrupt-data warning, is
// INVALID_ARGUMENT for its request only; T' > T is INVALID_ARGUMENT.
//
// Threading: Load may run on any thread. Each loaded model owns one
// cv::dnn::Net (not thread-safe); Sample()/Score() take a per-model mutex, so
// concurrent calls on one model run one after the other. stats() may be read
// from any thread.
#ifndef HILUMI_INFERENCE_ONNX_BACKEND_H_
#define HILUMI_INFERENCE_ONNX_BACKEND_H_

#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "hilumi/inference/backend.h"

namespace hilumi::inference {

// The tensor names a model uses for the contract's roles (config `names:`).
struct OnnxNames {
  std::string wrist = "wrist";                  // policy input
  std::string third = "third";                  // policy input
  std::string state = "state";                  // policy input
  std::string noise = "noise";                  // policy input
  std::string actions = "actions";              // policy output
  std::string earlier_wrist = "earlier_wrist";  // advantage input
  std::string earlier_third = "earlier_third";  // advantage input
  std::string earlier_state = "earlier_state";  // advantage input
  std::string current_wrist = "current_wrist";  // advantage input
  std::string current_third = "current_third";  // advantage input
  std::string current_state = "current_state";  // advantage input
  std::string advantage = "advantage";          // advantage output
};

struct OnnxOptions {
  enum class Actions { kAbsolute, kRelative };
  Actions actions = Actions::kAbsolute;  // what the policy's output poses are
  uint64_t seed = 1;                     // mixed with each request's FrameId into its noise
  uint32_t max_rows = 64;                // batch rows per forward pass, kMaxSamples..4096
  OnnxNames names;                       // tensor names of the models
};

// Counters of one loaded model (the load-time check pass is not counted).
struct OnnxStats {
  uint64_t calls = 0;           // Sample() / Score() calls
  uint64_t forward_passes = 0;  // cv::dnn::Net::forward() calls
  uint64_t rows = 0;            // batch rows run, summed over passes
};

class OnnxPolicyModel final : public PolicyModel {
 public:
  static Result<std::unique_ptr<OnnxPolicyModel>> Load(const ModelSpec& spec,
                                                       const OnnxOptions& options);
  ~OnnxPolicyModel() override;
  OnnxPolicyModel(const OnnxPolicyModel&) = delete;
  OnnxPolicyModel& operator=(const OnnxPolicyModel&) = delete;

  std::vector<Result<std::vector<msg::ActionChunk>>> Sample(
      std::span<const msg::PolicyRequest* const> batch) override;

  uint32_t chunk_length() const;  // T of the model
  OnnxStats stats() const;

 private:
  struct Impl;
  explicit OnnxPolicyModel(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

class OnnxAdvantageScorer final : public AdvantageScorer {
 public:
  static Result<std::unique_ptr<OnnxAdvantageScorer>> Load(const ModelSpec& spec,
                                                           const OnnxOptions& options);
  ~OnnxAdvantageScorer() override;
  OnnxAdvantageScorer(const OnnxAdvantageScorer&) = delete;
  OnnxAdvantageScorer& operator=(const OnnxAdvantageScorer&) = delete;

  std::vector<Result<double>> Score(std::span<const msg::AdvantageRequest* const> batch) override;

  OnnxStats stats() const;

 private:
  struct Impl;
  explicit OnnxAdvantageScorer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace hilumi::inference

#endif  // HILUMI_INFERENCE_ONNX_BACKEND_H_
