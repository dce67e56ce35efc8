#include "hilumi/models/feature_scaling.h"

namespace hilumi::models {

FeatureScaling FeatureScaling::Fit(const std::vector<const Matrix*>& blocks) {
  const Eigen::Index cols = blocks.front()->cols();
  Eigen::VectorXd sum = Eigen::VectorXd::Zero(cols);
  double n = 0;
  for (const Matrix* b : blocks) {
    sum += b->colwise().sum().transpose();
    n += static_cast<double>(b->rows());
  }
  FeatureScaling s;
  s.mean = sum / n;
  Eigen::VectorXd sq = Eigen::VectorXd::Zero(cols);  // centred, for accuracy
  for (const Matrix* b : blocks) {
    sq += (b->rowwise() - s.mean.transpose()).array().square().matrix().colwise().sum().transpose();
  }
  s.scale = (sq / n).array().sqrt().max(1e-3);
  return s;
}

Eigen::VectorXd FeatureScaling::Apply(const Eigen::VectorXd& x) const {
  return (x - mean).cwiseQuotient(scale);
}

Matrix FeatureScaling::Apply(const Matrix& rows) const {
  return (rows.rowwise() - mean.transpose()).array().rowwise() / scale.transpose().array();
}

}  // namespace hilumi::models
