// The reference advantage model f_psi(o_u, o_v, c): predicted progress from
// observation o_u to o_v under instruction c (SPEC "Advantage model training").
//
// A small MLP in Eigen: input [std(phi_u), std(phi_v), std(phi_v) - std(phi_u),
// PromptEmbedding(c)], two tanh hidden layers, one linear output. Trained with
// Adam on the MSE loss (f - (z_v - z_u))^2 over pairs u != v drawn uniformly
// within an episode, episodes chosen by Mix(new, history) (alpha = 0.5), with
// progress targets z from SPEC: base episodes t/(L-1), advantage segments
// t/(L-1) * L / Lbar_0. Training can continue from a previous model (its
// weights, standardisation and Lbar_0).
// Calibration (calibration.h): a model trained from scratch is f_psi0 and is
// calibrated per task on the base episodes it was trained on; a model trained
// from `init` carries init's calibration. Either way the model file stores it.
// Threading: Predict() is const and safe from many threads; Train() is a
// free-standing computation.
#ifndef HILUMI_MODELS_ADVANTAGE_MODEL_H_
#define HILUMI_MODELS_ADVANTAGE_MODEL_H_

#include <Eigen/Core>
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/models/calibration.h"
#include "hilumi/models/feature_scaling.h"
#include "hilumi/models/model_file.h"
#include "hilumi/models/training_data.h"

namespace hilumi::models {

struct AdvantageTrainOptions {
  size_t steps = 3000;          // Adam steps
  size_t batch = 64;            // pairs per step
  double learning_rate = 1e-3;  // peak; cosine decay to 10% over the steps
  double weight_decay = 1e-6;   // L2 on weights
  int hidden = 64;              // units per hidden layer (ignored when continuing)
  double alpha = 0.5;           // Mix weight of the new data
  uint64_t seed = 1;
  size_t calibration_horizon_k = 50;  // K of the tau_A calibration (round 0 only)
  double calibration_eta = 0.3;       // eta of the tau_A calibration (round 0 only)
};
Status ValidateAdvantageTrainOptions(const AdvantageTrainOptions& options);

class AdvantageModel {
 public:
  // Trains on `fresh` (and `history`, mixed by alpha); continues from `init` if given, which
  // must carry a calibration. `progress(step, loss)` is called every 100 steps.
  static Result<AdvantageModel> Train(const std::vector<const EpisodeData*>& fresh,
                                      const std::vector<const EpisodeData*>& history,
                                      const AdvantageTrainOptions& options,
                                      const AdvantageModel* init,
                                      const std::function<void(size_t, double)>& progress);

  static Result<AdvantageModel> Load(const std::string& path);
  // Writes the model with `provenance` (training data, parent, options) in its header.
  Status Save(const std::string& path, const nlohmann::json& provenance);

  // f(o_u, o_v, c) from the two observations' features.
  double Predict(const Eigen::VectorXd& features_u, const Eigen::VectorXd& features_v,
                 const std::string& prompt) const;

  // The per-task tau_A calibration; absent only in files written before it existed.
  const std::optional<AdvantageCalibration>& calibration() const { return calibration_; }

  double mean_base_length() const { return mean_base_length_; }
  double final_loss() const { return final_loss_; }
  const std::string& sha256() const { return sha256_; }
  const nlohmann::json& header() const { return header_; }

 private:
  Eigen::VectorXd Input(const Eigen::VectorXd& fu, const Eigen::VectorXd& fv,
                        const std::string& prompt) const;

  FeatureScaling scaling_;
  Matrix w1_, w2_, w3_;
  Eigen::VectorXd b1_, b2_, b3_;
  double mean_base_length_ = 0.0;
  double final_loss_ = 0.0;
  std::optional<AdvantageCalibration> calibration_;
  std::string sha256_;
  nlohmann::json header_;
};

}  // namespace hilumi::models

#endif  // HILUMI_MODELS_ADVANTAGE_MODEL_H_
