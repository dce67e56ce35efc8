// Per-feature standardisation shared by the reference models.
//
// Fit() takes training rows (one row per frame, kFeatureSize columns, possibly
// spread over several matrices) and stores the mean and the population
// standard deviation of every feature, floored at 1e-3 so constant features do
// not blow up. Apply() maps x to (x - mean) / scale. A model continuing from a
// previous round keeps that round's scaling so distances stay comparable.
// Threading: a value type; Apply() is const.
#ifndef HILUMI_MODELS_FEATURE_SCALING_H_
#define HILUMI_MODELS_FEATURE_SCALING_H_

#include <Eigen/Core>
#include <vector>

#include "hilumi/models/model_file.h"

namespace hilumi::models {

struct FeatureScaling {
  Eigen::VectorXd mean;
  Eigen::VectorXd scale;

  // Needs at least one row in total.
  static FeatureScaling Fit(const std::vector<const Matrix*>& blocks);
  Eigen::VectorXd Apply(const Eigen::VectorXd& x) const;
  Matrix Apply(const Matrix& rows) const;
};

}  // namespace hilumi::models

#endif  // HILUMI_MODELS_FEATURE_SCALING_H_
