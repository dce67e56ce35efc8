#include "hilumi/models/reference_policy.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <map>
#include <random>

#include "hilumi/math/advantage.h"
#include "hilumi/math/mix.h"
#include "hilumi/models/calibration.h"
#include "hilumi/models/features.h"

namespace hilumi::models {
namespace {

constexpr int kStep = 8;  // dp(3) + q_rel(4) + g(1)

double BlockWeight(const PolicyTrainOptions& o, FeatureBlock b) {
  switch (b) {
    case FeatureBlock::kColourMoments:
      return o.colour_weight;
    case FeatureBlock::kThumbnail:
      return o.thumbnail_weight;
    case FeatureBlock::kProprio:
      return o.proprio_weight;
  }
  return 1.0;
}

Eigen::Quaterniond QuatOf(const dataset::PoseVector& p) {
  return Eigen::Quaterniond(p[3], p[4], p[5], p[6]).normalized();
}

// The T actions after frame t, relative to the pose at t: the episode's actions, then its
// action tail; the last of them repeats past the end.
Eigen::RowVectorXd RelativeChunk(const EpisodeData& e, size_t t, size_t horizon) {
  Eigen::RowVectorXd out(static_cast<Eigen::Index>(horizon * kStep));
  const dataset::PoseVector& base = e.qpos[t];
  const Eigen::Quaterniond q0 = QuatOf(base);
  for (size_t k = 0; k < horizon; ++k) {
    const dataset::PoseVector& a = e.known_action(std::min(t + k, e.known_actions() - 1));
    Eigen::Quaterniond rel = q0.conjugate() * QuatOf(a);
    if (rel.w() < 0) rel.coeffs() *= -1;
    const Eigen::Index o = static_cast<Eigen::Index>(k * kStep);
    out.segment<3>(o) << a[0] - base[0], a[1] - base[1], a[2] - base[2];
    out.segment<4>(o + 3) << rel.w(), rel.x(), rel.y(), rel.z();
    out(o + 7) = a[7];
  }
  return out;
}

struct IndexedSample {
  const EpisodeData* episode;
  size_t frame;
  bool positive;
};

// Pointers to every sample of `samples`, or a uniform subset of `limit` of them (the same
// for a seed) when there are more.
std::vector<const IndexedSample*> UniformSubset(const std::vector<IndexedSample>& samples,
                                                size_t limit, uint64_t seed) {
  std::vector<const IndexedSample*> out;
  for (const IndexedSample& s : samples) out.push_back(&s);
  if (out.size() > limit) {
    std::mt19937_64 rng(seed);
    std::shuffle(out.begin(), out.end(), rng);
    out.resize(limit);
  }
  return out;
}

}  // namespace

Status ValidateLocalCorrection(size_t neighbours, double ridge) {
  if (neighbours == 1 || neighbours > kMaxLocalNeighbours) {
    return InvalidArgumentError("local neighbours L must be 0 (off) or 2.." +
                                std::to_string(kMaxLocalNeighbours) + ", got " +
                                std::to_string(neighbours));
  }
  if (!(ridge > 0) || !std::isfinite(ridge)) {
    return InvalidArgumentError("the local ridge must be finite and > 0");
  }
  return Status::Ok();
}

std::string TaggedPromptText(const std::string& instruction, bool positive) {
  return math::TagPrompt(instruction, positive);
}

TaggedPrompt SplitPrompt(const std::string& prompt) {
  for (bool positive : {true, false}) {
    const std::string tag = std::string(" ") + (positive ? math::kPositiveTag : math::kNegativeTag);
    if (prompt.size() >= tag.size() &&
        prompt.compare(prompt.size() - tag.size(), tag.size(), tag) == 0) {
      return {prompt.substr(0, prompt.size() - tag.size()), positive};
    }
  }
  return {prompt, true};
}

Result<ReferencePolicy> ReferencePolicy::Train(const std::vector<const EpisodeData*>& fresh,
                                               const std::vector<const EpisodeData*>& history,
                                               const AdvantageModel* labeler,
                                               const PolicyTrainOptions& options,
                                               const ReferencePolicy* init) {
  if (fresh.empty()) return InvalidArgumentError("no training episodes in the new data");
  if (options.chunk_length == 0) return InvalidArgumentError("chunk length T must be >= 1");
  if (options.neighbours == 0) return InvalidArgumentError("neighbours must be >= 1");
  if (!(options.alpha >= 0 && options.alpha <= 1)) {
    return InvalidArgumentError("alpha must be in [0, 1]");
  }
  if (!(options.other_label_weight >= 0 && options.other_label_weight <= 1)) {
    return InvalidArgumentError("other-label weight must be in [0, 1]");
  }
  for (double w : {options.colour_weight, options.thumbnail_weight, options.proprio_weight}) {
    if (!(w >= 0) || !std::isfinite(w)) {
      return InvalidArgumentError("feature block weights must be finite and >= 0");
    }
  }
  HILUMI_RETURN_IF_ERROR(ValidateLocalCorrection(options.local_neighbours, options.local_ridge));
  if (!options.plain_bc && labeler == nullptr) {
    return InvalidArgumentError(
        "ACBC needs an advantage model to label base samples (or choose plain BC)");
  }
  if (init != nullptr && init->chunk_length_ != options.chunk_length) {
    return InvalidArgumentError("the --init policy has chunk length " +
                                std::to_string(init->chunk_length_) + ", this run uses " +
                                std::to_string(options.chunk_length));
  }
  ReferencePolicy policy;
  policy.chunk_length_ = options.chunk_length;
  policy.neighbours_ = options.neighbours;
  policy.other_label_weight_ = options.other_label_weight;
  policy.local_neighbours_ = options.local_neighbours;
  policy.local_ridge_ = options.local_ridge;

  // Labels: base episodes scored by the advantage model, segments positive.
  std::vector<const EpisodeData*> base;
  for (const auto* set : {&fresh, &history}) {
    for (const EpisodeData* e : *set) {
      if (e->meta.stream == dataset::EpisodeStream::kAdvantage) {
        return InvalidArgumentError(e->file +
                                    ": an advantage segment (D^A); policy training takes base "
                                    "episodes and policy segments only");
      }
      if (e->meta.stream == dataset::EpisodeStream::kBase) base.push_back(e);
    }
  }
  std::map<const EpisodeData*, std::vector<math::AcbcLabel>> base_labels;
  if (!options.plain_bc && !base.empty()) {
    HILUMI_ASSIGN_OR_RETURN(BaseLabelsByTask labels,
                            LabelBaseByTask(
                                base,
                                [&](const EpisodeData& e) -> Result<std::vector<double>> {
                                  return KApartAdvantages(*labeler, e, options.horizon_k);
                                },
                                options.horizon_k, options.eta));
    base_labels = std::move(labels.labels);
    policy.stats_.kappa_by_task = std::move(labels.kappa_by_task);
  }
  auto make_samples = [&](const std::vector<const EpisodeData*>& eps) {
    std::vector<IndexedSample> out;
    for (const EpisodeData* e : eps) {
      // A whole demonstration (no trigger: base data, or an SFT demo stored as policy data)
      // that was not cut ends with the task done.
      const bool ends_done = e->meta.trigger.kind == "none" && !e->meta.truncated;
      // Frame t has a whole chunk if t + T <= its actions and action tail together.
      const size_t known = e->known_actions();
      const size_t whole =
          std::min(e->size(), known >= options.chunk_length ? known - options.chunk_length + 1 : 0);
      const size_t usable = ends_done ? e->size() : whole;
      policy.stats_.incomplete_chunks += e->size() - usable;
      for (size_t t = 0; t < usable; ++t) {
        bool positive = true;
        auto it = base_labels.find(e);
        if (it != base_labels.end()) positive = it->second[t] == math::AcbcLabel::kPositive;
        out.push_back({e, t, positive});
      }
    }
    return out;
  };
  const std::vector<IndexedSample> fresh_samples = make_samples(fresh);
  const std::vector<IndexedSample> hist_samples = make_samples(history);
  if (fresh_samples.empty() && hist_samples.empty()) {
    return InvalidArgumentError("no frame to index: every episode is shorter than a chunk (T = " +
                                std::to_string(options.chunk_length) + ") and ends mid-task");
  }
  std::vector<const IndexedSample*> chosen;
  std::vector<double> mix_weight;  // per chosen sample; empty: all 1
  if (hist_samples.empty()) {
    for (const IndexedSample& s : fresh_samples) chosen.push_back(&s);
  } else if (fresh_samples.empty()) {
    // No new frame has a whole chunk after it: the history alone, up to max_index of it
    // (a uniform subset, the same for a seed), with no Mix weights.
    chosen = UniformSubset(hist_samples, options.max_index, options.seed);
  } else {
    // Mix as sample weights, every sample once: a new sample weighs alpha / |new|, an old one
    // (1 - alpha) / |hist| (scaled so the weights average 1). Drawing the index from Mix with
    // replacement instead left out about 60 % of D_0's frames in round 1 (as many draws as
    // samples, half of them from the few new frames) and repeated each new frame about 8
    // times among the k neighbours (docs/reference-models.md).
    // Mix's own checks: alpha in [0, 1], a set that can be chosen is not empty.
    HILUMI_RETURN_IF_ERROR(math::MixSampler::Create(fresh_samples.size(), hist_samples.size(),
                                                    options.alpha, options.seed)
                               .status());
    const size_t room =
        options.max_index > fresh_samples.size() ? options.max_index - fresh_samples.size() : 0;
    const std::vector<const IndexedSample*> old = UniformSubset(hist_samples, room, options.seed);
    if (options.alpha > 0.0) {
      for (const IndexedSample& s : fresh_samples) chosen.push_back(&s);
    }
    if (options.alpha < 1.0) chosen.insert(chosen.end(), old.begin(), old.end());
    const double total = static_cast<double>(chosen.size());
    const double w_new = options.alpha * total / static_cast<double>(fresh_samples.size());
    const double w_old =
        old.empty() ? 0.0 : (1.0 - options.alpha) * total / static_cast<double>(old.size());
    for (size_t i = 0; i < chosen.size(); ++i) {
      mix_weight.push_back(options.alpha > 0.0 && i < fresh_samples.size() ? w_new : w_old);
    }
  }
  for (const IndexedSample* s : chosen) {
    if (s->episode->meta.stream == dataset::EpisodeStream::kPolicy) {
      ++policy.stats_.segment_samples;
    } else if (s->positive) {
      ++policy.stats_.positives;
    } else {
      ++policy.stats_.negatives;
    }
  }

  // Standardisation: from the previous round's policy, else from these samples.
  const Eigen::Index m = static_cast<Eigen::Index>(chosen.size());
  Matrix raw(m, kFeatureSize);
  for (Eigen::Index i = 0; i < m; ++i) {
    raw.row(i) = chosen[i]->episode->features.row(static_cast<Eigen::Index>(chosen[i]->frame));
  }
  policy.scaling_ = init != nullptr ? init->scaling_ : FeatureScaling::Fit({&raw});
  policy.weights_.resize(kFeatureSize);
  for (int i = 0; i < kFeatureSize; ++i) policy.weights_[i] = BlockWeight(options, BlockOf(i));
  policy.index_ =
      policy.scaling_.Apply(raw).array().rowwise() * policy.weights_.transpose().array().sqrt();
  policy.chunks_.resize(m, static_cast<Eigen::Index>(options.chunk_length * kStep));
  std::map<std::string, uint32_t> task_ids;
  for (Eigen::Index i = 0; i < m; ++i) {
    const IndexedSample& s = *chosen[i];
    policy.chunks_.row(i) = RelativeChunk(*s.episode, s.frame, options.chunk_length);
    policy.labels_.push_back(s.positive ? 1 : 0);
    policy.mix_weight_.push_back(mix_weight.empty() ? 1.0 : mix_weight[static_cast<size_t>(i)]);
    auto [it, added] =
        task_ids.emplace(s.episode->meta.task, static_cast<uint32_t>(task_ids.size()));
    if (added) policy.tasks_.push_back(s.episode->meta.task);
    policy.task_of_.push_back(it->second);
  }
  return policy;
}

Result<std::vector<PoseChunk>> ReferencePolicy::Sample(const Eigen::VectorXd& features,
                                                       const dataset::PoseVector& qpos,
                                                       const std::string& prompt, size_t n,
                                                       uint64_t seed) const {
  if (features.size() != kFeatureSize) {
    return InvalidArgumentError("features have " + std::to_string(features.size()) +
                                " entries, expected " + std::to_string(kFeatureSize));
  }
  if (n == 0) return InvalidArgumentError("number of samples N must be >= 1");
  const TaggedPrompt tagged = SplitPrompt(prompt);
  const auto task = std::find(tasks_.begin(), tasks_.end(), tagged.instruction);
  if (task == tasks_.end()) {
    return InvalidArgumentError("prompt '" + tagged.instruction +
                                "': this policy was not trained on that instruction");
  }
  const uint32_t task_id = static_cast<uint32_t>(task - tasks_.begin());
  const Eigen::RowVectorXd query =
      (scaling_.Apply(features).array() * weights_.array().sqrt()).transpose();
  // Hard conditioning (other_label_weight_ == 0) keeps only samples with the prompt's label
  // (any label if the index has none); soft conditioning keeps all and down-weights the rest.
  const bool hard = other_label_weight_ <= 0.0;
  std::vector<std::pair<double, Eigen::Index>> candidates;
  for (int pass = 0; pass < 2 && candidates.empty(); ++pass) {
    for (Eigen::Index i = 0; i < index_.rows(); ++i) {
      if (task_of_[i] != task_id) continue;
      if (hard && pass == 0 && (labels_[i] == 1) != tagged.positive) continue;
      candidates.emplace_back((index_.row(i) - query).squaredNorm(), i);
    }
  }
  const size_t k = std::min(neighbours_, candidates.size());
  const size_t local = std::min(local_neighbours_, candidates.size());
  const size_t keep = std::max(k, local);
  std::partial_sort(candidates.begin(), candidates.begin() + static_cast<long>(keep),
                    candidates.end());
  candidates.resize(keep);
  // Kernel weights of the first `count` candidates: Gaussian in the squared distance with the
  // median of them as bandwidth, times the label factor and the Mix weight.
  auto kernel = [&](size_t count) {
    const double bandwidth = std::max(candidates[count / 2].first, 1e-9);
    std::vector<double> w;
    for (size_t i = 0; i < count; ++i) {
      const auto& c = candidates[i];
      const bool match = (labels_[c.second] == 1) == tagged.positive;
      w.push_back(std::exp(-(c.first - candidates[0].first) / bandwidth) *
                  (match || hard ? 1.0 : other_label_weight_) *
                  mix_weight_[static_cast<size_t>(c.second)]);
    }
    return w;
  };
  const std::vector<double> weights = kernel(k);
  const Matrix correction =
      local >= 2 ? LocalCorrection(candidates, kernel(local), k, query) : Matrix();
  std::mt19937_64 rng(seed);
  std::discrete_distribution<size_t> pick(weights.begin(), weights.end());
  const Eigen::Vector3d p0(qpos[0], qpos[1], qpos[2]);
  const Eigen::Quaterniond q0 = QuatOf(qpos);
  std::vector<PoseChunk> out(n);
  for (size_t s = 0; s < n; ++s) {
    const size_t which = pick(rng);
    Eigen::RowVectorXd chunk = chunks_.row(candidates[which].second);
    if (correction.rows() > 0) chunk += correction.row(static_cast<Eigen::Index>(which));
    out[s].resize(chunk_length_);
    for (size_t j = 0; j < chunk_length_; ++j) {
      const Eigen::Index o = static_cast<Eigen::Index>(j * kStep);
      const Eigen::Vector3d p = p0 + chunk.segment<3>(o).transpose();
      const Eigen::Quaterniond rel(chunk(o + 3), chunk(o + 4), chunk(o + 5), chunk(o + 6));
      const Eigen::Quaterniond q = (q0 * rel).normalized();
      out[s][j] = {
          static_cast<float>(p.x()), static_cast<float>(p.y()),
          static_cast<float>(p.z()), static_cast<float>(q.w()),
          static_cast<float>(q.x()), static_cast<float>(q.y()),
          static_cast<float>(q.z()), static_cast<float>(std::clamp(chunk(o + 7), 0.0, 1.0))};
    }
  }
  return out;
}

Matrix ReferencePolicy::LocalCorrection(
    const std::vector<std::pair<double, Eigen::Index>>& candidates,
    const std::vector<double>& weights, size_t draws, const Eigen::RowVectorXd& query) const {
  const Eigen::Index l = static_cast<Eigen::Index>(weights.size());
  if (l < 2) return Matrix();
  // Offsets from the query (X) and chunks (Y) of the L samples, centred on their weighted
  // means and scaled by sqrt(weight): the weighted ridge fit Y ~ X B of the slope B.
  const Eigen::Index d = index_.cols(), c = chunks_.cols();
  Matrix x(l, d), y(l, c);
  for (Eigen::Index i = 0; i < l; ++i) {
    x.row(i) = index_.row(candidates[static_cast<size_t>(i)].second) - query;
    y.row(i) = chunks_.row(candidates[static_cast<size_t>(i)].second);
  }
  const Eigen::Map<const Eigen::VectorXd> w(weights.data(), l);
  const double total = w.sum();
  if (!(total > 0)) return Matrix();
  const Eigen::RowVectorXd x_mean = (w.transpose() * x) / total;
  const Eigen::RowVectorXd y_mean = (w.transpose() * y) / total;
  const Eigen::VectorXd root = w.cwiseSqrt();
  const Matrix xc = root.asDiagonal() * (x.rowwise() - x_mean);
  const Matrix yc = root.asDiagonal() * (y.rowwise() - y_mean);
  // Dual form, L x L: B = Xc^T (Xc Xc^T + lambda I)^-1 Yc, lambda a multiple of the samples'
  // weighted spread trace(G) / L, so the ridge means the same at any feature scale.
  Matrix gram = xc * xc.transpose();
  const double spread = gram.trace();
  // All L samples at one point: no slope to fit. Spread that is only rounding in the weighted
  // means (tiny beside the samples' distance from the query) counts as none.
  if (!(spread > 1e-10 * (root.asDiagonal() * x).squaredNorm()) || !(spread > 0)) {
    return Matrix();
  }
  gram.diagonal().array() += local_ridge_ * spread / static_cast<double>(l);
  // A drawn sample j moves by (query - f_j) B = -(x_j Xc^T) (Xc Xc^T + lambda I)^-1 Yc: solve
  // for the k drawn offsets rather than for every chunk column.
  Matrix drawn_x(static_cast<Eigen::Index>(draws), d);
  for (size_t j = 0; j < draws; ++j) {
    drawn_x.row(static_cast<Eigen::Index>(j)) = index_.row(candidates[j].second) - query;
  }
  const Matrix z = gram.ldlt().solve(xc * drawn_x.transpose());  // L x k
  Matrix moved = -(z.transpose() * yc);
  // The correction grows with the query's distance from its neighbours. A moved chunk stays,
  // column by column, within the L chunks' range widened by that range on either side: the fit
  // may interpolate and extrapolate a little, not run off.
  const Eigen::RowVectorXd lo = y.colwise().minCoeff(), hi = y.colwise().maxCoeff();
  const Eigen::RowVectorXd range = hi - lo;
  for (Eigen::Index j = 0; j < moved.rows(); ++j) {
    const auto recorded = chunks_.row(candidates[static_cast<size_t>(j)].second);
    moved.row(j) = (recorded + moved.row(j)).cwiseMax(lo - range).cwiseMin(hi + range) - recorded;
  }
  return moved;
}

Status ReferencePolicy::Save(const std::string& path, const nlohmann::json& provenance) {
  ModelFile file;
  file.kind = "policy";
  file.header = provenance;
  file.header["chunk_length"] = chunk_length_;
  file.header["neighbours"] = neighbours_;
  file.header["other_label_weight"] = other_label_weight_;
  file.header["local_neighbours"] = local_neighbours_;
  file.header["local_ridge"] = local_ridge_;
  file.header["tasks"] = tasks_;
  file.header["labels"] = {{"kappa_by_task", stats_.kappa_by_task},
                           {"positives", stats_.positives},
                           {"negatives", stats_.negatives},
                           {"segment_samples", stats_.segment_samples},
                           {"incomplete_chunks", stats_.incomplete_chunks}};
  file.tensors["mean"] = scaling_.mean.transpose();
  file.tensors["scale"] = scaling_.scale.transpose();
  file.tensors["weights"] = weights_.transpose();
  file.tensors["index"] = index_;
  file.tensors["chunks"] = chunks_;
  Matrix meta(static_cast<Eigen::Index>(labels_.size()), 2);
  for (size_t i = 0; i < labels_.size(); ++i) {
    meta(static_cast<Eigen::Index>(i), 0) = labels_[i];
    meta(static_cast<Eigen::Index>(i), 1) = task_of_[i];
  }
  file.tensors["label_task"] = meta;
  Matrix mix(static_cast<Eigen::Index>(mix_weight_.size()), 1);
  for (size_t i = 0; i < mix_weight_.size(); ++i)
    mix(static_cast<Eigen::Index>(i), 0) = mix_weight_[i];
  file.tensors["mix_weight"] = mix;
  HILUMI_RETURN_IF_ERROR(WriteModelFile(path, file));
  sha256_ = file.sha256;
  return Status::Ok();
}

Result<ReferencePolicy> ReferencePolicy::Load(const std::string& path) {
  HILUMI_ASSIGN_OR_RETURN(ModelFile file, ReadModelFile(path, "policy"));
  ReferencePolicy p;
  try {
    p.chunk_length_ = file.header.at("chunk_length").get<size_t>();
    p.neighbours_ = file.header.at("neighbours").get<size_t>();
    p.other_label_weight_ = file.header.at("other_label_weight").get<double>();
    // Files written before the local correction: off.
    p.local_neighbours_ = file.header.value("local_neighbours", size_t{0});
    p.local_ridge_ = file.header.value("local_ridge", 1.0);
    p.tasks_ = file.header.at("tasks").get<std::vector<std::string>>();
    const auto& labels = file.header.at("labels");
    p.stats_.kappa_by_task = labels.at("kappa_by_task").get<std::map<std::string, double>>();
    p.stats_.positives = labels.at("positives").get<size_t>();
    p.stats_.negatives = labels.at("negatives").get<size_t>();
    p.stats_.segment_samples = labels.at("segment_samples").get<size_t>();
    p.stats_.incomplete_chunks = labels.value("incomplete_chunks", size_t{0});  // older files
  } catch (const nlohmann::json::exception& e) {
    return DataLossError(path + ": policy header: " + e.what());
  }
  if (p.chunk_length_ == 0 || p.neighbours_ == 0 ||
      !ValidateLocalCorrection(p.local_neighbours_, p.local_ridge_).ok()) {
    return DataLossError(path + ": bad header");
  }
  auto take = [&](const char* name, Eigen::Index rows, Eigen::Index cols) {
    auto t = TakeTensor(file, name, rows, cols);
    return t.ok() ? t : Result<Matrix>(t.status().WithContext(path));
  };
  HILUMI_ASSIGN_OR_RETURN(Matrix mean, take("mean", 1, kFeatureSize));
  HILUMI_ASSIGN_OR_RETURN(Matrix scale, take("scale", 1, kFeatureSize));
  HILUMI_ASSIGN_OR_RETURN(Matrix weights, take("weights", 1, kFeatureSize));
  HILUMI_ASSIGN_OR_RETURN(p.index_, take("index", -1, kFeatureSize));
  const Eigen::Index m = p.index_.rows();
  if (m == 0) return DataLossError(path + ": empty policy index");
  HILUMI_ASSIGN_OR_RETURN(p.chunks_,
                          take("chunks", m, static_cast<Eigen::Index>(p.chunk_length_ * kStep)));
  HILUMI_ASSIGN_OR_RETURN(Matrix meta, take("label_task", m, 2));
  p.scaling_.mean = mean.row(0).transpose();
  p.scaling_.scale = scale.row(0).transpose();
  p.weights_ = weights.row(0).transpose();
  for (Eigen::Index i = 0; i < m; ++i) {
    p.labels_.push_back(meta(i, 0) > 0.5 ? 1 : 0);
    const double task = meta(i, 1);  // checked before the cast, which is undefined out of range
    if (!(task >= 0 && task < static_cast<double>(p.tasks_.size()))) {
      return DataLossError(path + ": sample task id out of range");
    }
    p.task_of_.push_back(static_cast<uint32_t>(task));
  }
  if (file.tensors.count("mix_weight") == 0) {
    p.mix_weight_.assign(static_cast<size_t>(m), 1.0);  // files from before Mix weights
  } else {
    HILUMI_ASSIGN_OR_RETURN(Matrix mix, take("mix_weight", m, 1));
    for (Eigen::Index i = 0; i < m; ++i) {
      if (!(mix(i, 0) >= 0.0 && std::isfinite(mix(i, 0)))) {
        return DataLossError(path + ": a Mix weight is negative or not finite");
      }
      p.mix_weight_.push_back(mix(i, 0));
    }
  }
  p.sha256_ = file.sha256;
  return p;
}

}  // namespace hilumi::models
