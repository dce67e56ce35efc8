#include "hilumi/models/advantage_model.h"

#include <cmath>
#include <numbers>
#include <optional>
#include <random>

#include "hilumi/math/mix.h"
#include "hilumi/math/progress.h"
#include "hilumi/models/features.h"

namespace hilumi::models {
namespace {

constexpr int kInput = 3 * kFeatureSize + kPromptEmbedding;

// Progress targets of every episode, per SPEC.
Result<std::vector<std::vector<double>>> Targets(const std::vector<const EpisodeData*>& eps,
                                                 double mean_base_length) {
  std::vector<std::vector<double>> out;
  for (const EpisodeData* e : eps) {
    auto z = e->meta.stream == dataset::EpisodeStream::kBase
                 ? math::BaseProgressTargets(e->size())
                 : math::SegmentProgressTargets(e->size(), mean_base_length);
    if (!z.ok()) return z.status().WithContext(e->file);
    out.push_back(std::move(*z));
  }
  return out;
}

void Glorot(Matrix& m, std::mt19937_64& rng) {
  const double limit = std::sqrt(6.0 / static_cast<double>(m.rows() + m.cols()));
  std::uniform_real_distribution<double> u(-limit, limit);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = u(rng);
}

struct Adam {
  Matrix m, v;
  void Init(const Matrix& like) {
    m = Matrix::Zero(like.rows(), like.cols());
    v = m;
  }
  void Step(Matrix& param, const Matrix& grad, double lr, size_t t) {
    constexpr double kB1 = 0.9, kB2 = 0.999, kEps = 1e-8;
    m = kB1 * m + (1 - kB1) * grad;
    v = kB2 * v + (1 - kB2) * grad.cwiseProduct(grad);
    const double c1 = 1 - std::pow(kB1, static_cast<double>(t));
    const double c2 = 1 - std::pow(kB2, static_cast<double>(t));
    param.array() -= lr * (m.array() / c1) / ((v.array() / c2).sqrt() + kEps);
  }
};

}  // namespace

Status ValidateAdvantageTrainOptions(const AdvantageTrainOptions& o) {
  if (o.steps == 0) return InvalidArgumentError("steps must be at least 1");
  if (o.batch == 0) return InvalidArgumentError("batch must be at least 1");
  if (!(o.learning_rate > 0) || !std::isfinite(o.learning_rate)) {
    return InvalidArgumentError("learning rate must be > 0");
  }
  if (o.hidden < 1 || o.hidden > 4096) return InvalidArgumentError("hidden must be in 1..4096");
  if (!(o.alpha > 0 && o.alpha <= 1)) return InvalidArgumentError("alpha must be in (0, 1]");
  if (!(o.weight_decay >= 0)) return InvalidArgumentError("weight decay must be >= 0");
  if (o.calibration_horizon_k == 0) return InvalidArgumentError("calibration K must be >= 1");
  if (!(o.calibration_eta > 0 && o.calibration_eta <= 1)) {
    return InvalidArgumentError("calibration eta must be in (0, 1]");
  }
  return Status::Ok();
}

Eigen::VectorXd AdvantageModel::Input(const Eigen::VectorXd& fu, const Eigen::VectorXd& fv,
                                      const std::string& prompt) const {
  Eigen::VectorXd x(kInput);
  const Eigen::VectorXd su = scaling_.Apply(fu);
  const Eigen::VectorXd sv = scaling_.Apply(fv);
  x << su, sv, sv - su, PromptEmbedding(prompt);
  return x;
}

double AdvantageModel::Predict(const Eigen::VectorXd& fu, const Eigen::VectorXd& fv,
                               const std::string& prompt) const {
  const Eigen::VectorXd x = Input(fu, fv, prompt);
  const Eigen::VectorXd a1 = (w1_ * x + b1_).array().tanh();
  const Eigen::VectorXd a2 = (w2_ * a1 + b2_).array().tanh();
  return (w3_ * a2 + b3_)(0);
}

Result<AdvantageModel> AdvantageModel::Train(const std::vector<const EpisodeData*>& fresh,
                                             const std::vector<const EpisodeData*>& history,
                                             const AdvantageTrainOptions& options,
                                             const AdvantageModel* init,
                                             const std::function<void(size_t, double)>& progress) {
  HILUMI_RETURN_IF_ERROR(ValidateAdvantageTrainOptions(options));
  if (fresh.empty()) return InvalidArgumentError("no training episodes in the new data");
  for (const auto* set : {&fresh, &history}) {
    for (const EpisodeData* e : *set) {
      if (e->size() < 2) return InvalidArgumentError(e->file + ": fewer than 2 frames");
      if (e->meta.stream == dataset::EpisodeStream::kPolicy) {
        return InvalidArgumentError(e->file +
                                    ": a policy segment (D^P); advantage training takes base "
                                    "episodes and advantage segments only");
      }
    }
  }
  if (init != nullptr && !init->calibration_) {
    return InvalidArgumentError(
        "the --init model carries no tau_A calibration (written before per-task calibration); "
        "retrain round 0 without --init");
  }
  AdvantageModel model;
  // Lbar_0 from the base episodes present, else from the model we continue.
  std::vector<size_t> base_lengths;
  for (const auto* set : {&fresh, &history}) {
    for (const EpisodeData* e : *set) {
      if (e->meta.stream == dataset::EpisodeStream::kBase) base_lengths.push_back(e->size());
    }
  }
  if (!base_lengths.empty()) {
    HILUMI_ASSIGN_OR_RETURN(model.mean_base_length_, math::MeanBaseLength(base_lengths));
  } else if (init != nullptr) {
    model.mean_base_length_ = init->mean_base_length_;
  } else {
    return InvalidArgumentError(
        "no base episodes in the data and no --init model: Lbar_0 (mean base length) is "
        "needed for segment progress targets");
  }
  HILUMI_ASSIGN_OR_RETURN(auto fresh_z, Targets(fresh, model.mean_base_length_));
  HILUMI_ASSIGN_OR_RETURN(auto hist_z, Targets(history, model.mean_base_length_));

  std::mt19937_64 rng(options.seed);
  if (init != nullptr) {
    model.scaling_ = init->scaling_;
    model.w1_ = init->w1_, model.w2_ = init->w2_, model.w3_ = init->w3_;
    model.b1_ = init->b1_, model.b2_ = init->b2_, model.b3_ = init->b3_;
  } else {
    std::vector<const Matrix*> rows;
    for (const EpisodeData* e : fresh) rows.push_back(&e->features);
    model.scaling_ = FeatureScaling::Fit(rows);
    const int h = options.hidden;
    model.w1_.resize(h, kInput), model.w2_.resize(h, h), model.w3_.resize(1, h);
    Glorot(model.w1_, rng), Glorot(model.w2_, rng), Glorot(model.w3_, rng);
    model.b1_ = Eigen::VectorXd::Zero(h), model.b2_ = Eigen::VectorXd::Zero(h);
    model.b3_ = Eigen::VectorXd::Zero(1);
  }

  // Pairs come from math::ProgressPairSampler, one per set; Mix decides which set each draws
  // from (alpha for the new data, SPEC "Mix").
  HILUMI_ASSIGN_OR_RETURN(math::ProgressPairSampler fresh_pairs,
                          math::ProgressPairSampler::Create(fresh_z, rng()));
  std::optional<math::ProgressPairSampler> hist_pairs;
  if (!history.empty()) {
    HILUMI_ASSIGN_OR_RETURN(hist_pairs, math::ProgressPairSampler::Create(hist_z, rng()));
  }
  HILUMI_ASSIGN_OR_RETURN(
      math::MixSampler mix,
      math::MixSampler::Create(fresh_pairs.frames(), hist_pairs ? hist_pairs->frames() : 0,
                               history.empty() ? 1.0 : options.alpha, rng()));

  // Pre-standardised features, one matrix per episode, to keep the inner loop lean.
  auto standardise = [&](const std::vector<const EpisodeData*>& eps) {
    std::vector<Matrix> out;
    for (const EpisodeData* e : eps) {
      out.push_back(model.scaling_.Apply(e->features));
    }
    return out;
  };
  const std::vector<Matrix> fresh_s = standardise(fresh), hist_s = standardise(history);

  Adam a_w1, a_w2, a_w3, a_b1, a_b2, a_b3;
  a_w1.Init(model.w1_), a_w2.Init(model.w2_), a_w3.Init(model.w3_);
  Matrix b1 = model.b1_, b2 = model.b2_, b3 = model.b3_;
  a_b1.Init(b1), a_b2.Init(b2), a_b3.Init(b3);
  const Eigen::Index batch = static_cast<Eigen::Index>(options.batch);
  Matrix x(kInput, batch);
  Eigen::RowVectorXd y(batch);
  double running = 0.0;
  for (size_t step = 1; step <= options.steps; ++step) {
    for (Eigen::Index j = 0; j < batch; ++j) {
      const bool is_new = mix.DrawSource() == math::MixSource::kNew;
      const math::ProgressPair pair = is_new ? fresh_pairs.Draw() : hist_pairs->Draw();
      const EpisodeData* e = (is_new ? fresh : history)[pair.episode];
      const Matrix& s = (is_new ? fresh_s : hist_s)[pair.episode];
      const auto su = s.row(static_cast<Eigen::Index>(pair.u)).transpose();
      const auto sv = s.row(static_cast<Eigen::Index>(pair.v)).transpose();
      x.col(j) << su, sv, sv - su, PromptEmbedding(e->meta.task);
      y(j) = pair.target;
    }
    // Forward.
    const Matrix z1 = (model.w1_ * x).colwise() + b1.col(0);
    const Matrix a1 = z1.array().tanh();
    const Matrix z2 = (model.w2_ * a1).colwise() + b2.col(0);
    const Matrix a2 = z2.array().tanh();
    const Eigen::RowVectorXd out = (model.w3_ * a2).array() + b3(0, 0);
    const Eigen::RowVectorXd err = out - y;
    const double loss = err.squaredNorm() / static_cast<double>(batch);
    running = step == 1 ? loss : 0.98 * running + 0.02 * loss;
    // Backward (mean over the batch).
    const Eigen::RowVectorXd g_out = 2.0 * err / static_cast<double>(batch);
    const Matrix g_w3 = g_out * a2.transpose() + options.weight_decay * model.w3_;
    const Matrix g_b3 = Matrix::Constant(1, 1, g_out.sum());
    const Matrix g_a2 = model.w3_.transpose() * g_out;
    const Matrix g_z2 = g_a2.array() * (1 - a2.array().square());
    const Matrix g_w2 = g_z2 * a1.transpose() + options.weight_decay * model.w2_;
    const Matrix g_b2 = g_z2.rowwise().sum();
    const Matrix g_a1 = model.w2_.transpose() * g_z2;
    const Matrix g_z1 = g_a1.array() * (1 - a1.array().square());
    const Matrix g_w1 = g_z1 * x.transpose() + options.weight_decay * model.w1_;
    const Matrix g_b1 = g_z1.rowwise().sum();
    const double progress_frac = static_cast<double>(step - 1) / static_cast<double>(options.steps);
    const double lr = options.learning_rate *
                      (0.1 + 0.9 * 0.5 * (1 + std::cos(std::numbers::pi * progress_frac)));
    a_w1.Step(model.w1_, g_w1, lr, step), a_w2.Step(model.w2_, g_w2, lr, step);
    a_w3.Step(model.w3_, g_w3, lr, step);
    a_b1.Step(b1, g_b1, lr, step), a_b2.Step(b2, g_b2, lr, step), a_b3.Step(b3, g_b3, lr, step);
    if (!std::isfinite(loss)) return InternalError("advantage training diverged (loss not finite)");
    if (progress && (step % 100 == 0 || step == options.steps)) progress(step, running);
  }
  model.b1_ = b1.col(0), model.b2_ = b2.col(0), model.b3_ = b3.col(0);
  model.final_loss_ = running;
  if (init != nullptr) {
    // tau_A belongs to f_psi0: every later round keeps it.
    model.calibration_ = init->calibration_;
    if (model.calibration_->source_sha256.empty())
      model.calibration_->source_sha256 = init->sha256_;
  } else {
    std::vector<const EpisodeData*> all = fresh;
    all.insert(all.end(), history.begin(), history.end());
    HILUMI_ASSIGN_OR_RETURN(
        model.calibration_,
        CalibrateAdvantage(model, all, options.calibration_horizon_k, options.calibration_eta));
  }
  return model;
}

Status AdvantageModel::Save(const std::string& path, const nlohmann::json& provenance) {
  ModelFile file;
  file.kind = "advantage";
  file.header = provenance;
  file.header["mean_base_length"] = mean_base_length_;
  file.header["final_loss"] = final_loss_;
  if (calibration_) file.header["calibration"] = calibration_->ToJson();
  file.tensors["mean"] = scaling_.mean.transpose();
  file.tensors["scale"] = scaling_.scale.transpose();
  file.tensors["w1"] = w1_, file.tensors["w2"] = w2_, file.tensors["w3"] = w3_;
  file.tensors["b1"] = b1_.transpose(), file.tensors["b2"] = b2_.transpose();
  file.tensors["b3"] = b3_.transpose();
  HILUMI_RETURN_IF_ERROR(WriteModelFile(path, file));
  sha256_ = file.sha256;
  header_ = file.header;
  return Status::Ok();
}

Result<AdvantageModel> AdvantageModel::Load(const std::string& path) {
  HILUMI_ASSIGN_OR_RETURN(ModelFile file, ReadModelFile(path, "advantage"));
  AdvantageModel m;
  auto vec = [&](const std::string& name, Eigen::Index n, Eigen::VectorXd& out) -> Status {
    HILUMI_ASSIGN_OR_RETURN(Matrix t, TakeTensor(file, name, 1, n));
    out = t.row(0).transpose();
    return Status::Ok();
  };
  Status st = vec("mean", kFeatureSize, m.scaling_.mean);
  if (st.ok()) st = vec("scale", kFeatureSize, m.scaling_.scale);
  if (!st.ok()) return st.WithContext(path);
  auto w1 = TakeTensor(file, "w1", -1, kInput);
  if (!w1.ok()) return w1.status().WithContext(path);
  m.w1_ = *w1;
  const Eigen::Index h = m.w1_.rows();
  auto w2 = TakeTensor(file, "w2", h, h);
  auto w3 = TakeTensor(file, "w3", 1, h);
  if (!w2.ok()) return w2.status().WithContext(path);
  if (!w3.ok()) return w3.status().WithContext(path);
  m.w2_ = *w2, m.w3_ = *w3;
  st = vec("b1", h, m.b1_);
  if (st.ok()) st = vec("b2", h, m.b2_);
  if (st.ok()) st = vec("b3", 1, m.b3_);
  if (!st.ok()) return st.WithContext(path);
  const auto lbar = file.header.find("mean_base_length");
  const auto loss = file.header.find("final_loss");
  if (lbar == file.header.end() || !lbar->is_number() || !(lbar->get<double>() > 0) ||
      !std::isfinite(lbar->get<double>())) {
    return DataLossError(path + ": header has no valid mean_base_length");
  }
  if (loss == file.header.end() || !loss->is_number()) {
    return DataLossError(path + ": header has no valid final_loss");
  }
  m.mean_base_length_ = lbar->get<double>();
  m.final_loss_ = loss->get<double>();
  if (file.header.contains("calibration")) {
    auto calibration = AdvantageCalibration::FromJson(file.header["calibration"]);
    if (!calibration.ok()) return calibration.status().WithContext(path);
    m.calibration_ = std::move(*calibration);
  }
  m.sha256_ = file.sha256;
  m.header_ = file.header;
  return m;
}

}  // namespace hilumi::models
