#include "hilumi/math/energy_score.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>

namespace hilumi::math {
namespace {

using Eigen::AngleAxisd;
using Eigen::Quaterniond;
using Eigen::Vector3d;

Action At(double x, double y, double z, const Quaterniond& q = Quaterniond::Identity(),
          double g = 0.0) {
  Action a;
  a.position = Vector3d(x, y, z);
  a.orientation = q;
  a.gripper = g;
  return a;
}

// ---- an independent reference: long double, rotation matrices, trace formula ----

using Mat3 = std::array<std::array<long double, 3>, 3>;

Mat3 ToMatrix(const Quaterniond& q) {
  const long double w = q.w(), x = q.x(), y = q.y(), z = q.z();
  return Mat3{{{1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)},
               {2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)},
               {2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)}}};
}

long double ReferenceRho(const Chunk& a, const Chunk& b, const ChunkWeights& w) {
  long double sum = 0;
  for (size_t k = 0; k < a.size(); ++k) {
    long double dp = 0;
    for (int i = 0; i < 3; ++i) {
      const long double d = static_cast<long double>(a[k].position[i]) - b[k].position[i];
      dp += d * d;
    }
    const Mat3 ra = ToMatrix(a[k].orientation), rb = ToMatrix(b[k].orientation);
    long double trace = 0;  // tr(Ra^T Rb) = sum_ij Ra_ij Rb_ij
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) trace += ra[i][j] * rb[i][j];
    const long double c = std::clamp((trace - 1) / 2, -1.0L, 1.0L);
    const long double dr = std::acos(c);
    const long double dg = static_cast<long double>(a[k].gripper) - b[k].gripper;
    sum += w.position * dp + w.rotation * dr * dr + w.gripper * dg * dg;
  }
  return std::sqrt(sum / a.size());
}

long double ReferenceEs(const std::vector<Chunk>& s, const Chunk& h, const ChunkWeights& w) {
  const long double n = s.size();
  long double fit = 0, spread = 0;
  for (const Chunk& c : s) fit += ReferenceRho(c, h, w);
  for (size_t i = 0; i < s.size(); ++i)
    for (size_t j = 0; j < s.size(); ++j)
      if (i != j) spread += ReferenceRho(s[i], s[j], w);  // every ordered pair, as written
  return fit / n - spread / (2 * n * (n - 1));
}

Chunk RandomChunk(std::mt19937_64& rng, size_t t, double spread) {
  std::normal_distribution<double> n(0.0, 1.0);
  Chunk c;
  for (size_t k = 0; k < t; ++k) {
    Quaterniond q(n(rng), n(rng), n(rng), n(rng));
    q.normalize();
    c.push_back(At(spread * n(rng), spread * n(rng), spread * n(rng), q, 0.05 * n(rng)));
  }
  return c;
}

// ---- chunk distance ----

TEST(ChunkDistanceTest, IdenticalChunksAreZero) {
  std::mt19937_64 rng(1);
  Chunk c = RandomChunk(rng, 20, 0.3);
  EXPECT_EQ(*ChunkDistance(c, c), 0.0);
}

TEST(ChunkDistanceTest, PureTranslationUsesLambdaP) {
  // rho^2 = 0.5 * |(3,4,0)|^2 = 12.5 with the paper's weights.
  Chunk a = {At(0, 0, 0)}, b = {At(3, 4, 0)};
  EXPECT_DOUBLE_EQ(*ChunkDistanceSquared(a, b), 12.5);
}

TEST(ChunkDistanceTest, HalfTurnUsesLambdaRTimesPiSquared) {
  Chunk a = {At(0, 0, 0)};
  Chunk b = {At(0, 0, 0, Quaterniond(AngleAxisd(std::numbers::pi, Vector3d::UnitX())))};
  EXPECT_NEAR(*ChunkDistanceSquared(a, b), 0.25 * std::numbers::pi * std::numbers::pi, 1e-12);
}

TEST(ChunkDistanceTest, AveragesOverTheChunk) {
  // Two steps: gripper differs by 1 in the second only -> rho^2 = 0.25 * 1 / 2.
  Chunk a = {At(0, 0, 0), At(0, 0, 0, Quaterniond::Identity(), 0.0)};
  Chunk b = {At(0, 0, 0), At(0, 0, 0, Quaterniond::Identity(), 1.0)};
  EXPECT_DOUBLE_EQ(*ChunkDistanceSquared(a, b), 0.125);
}

TEST(ChunkDistanceTest, IsSymmetric) {
  std::mt19937_64 rng(2);
  for (int i = 0; i < 50; ++i) {
    Chunk a = RandomChunk(rng, 20, 0.2), b = RandomChunk(rng, 20, 0.2);
    EXPECT_DOUBLE_EQ(*ChunkDistance(a, b), *ChunkDistance(b, a));
  }
}

TEST(ChunkDistanceTest, SatisfiesTriangleInequality) {
  std::mt19937_64 rng(3);
  for (int i = 0; i < 200; ++i) {
    Chunk a = RandomChunk(rng, 5, 0.2), b = RandomChunk(rng, 5, 0.2), c = RandomChunk(rng, 5, 0.2);
    EXPECT_LE(*ChunkDistance(a, c), *ChunkDistance(a, b) + *ChunkDistance(b, c) + 1e-12);
  }
}

TEST(ChunkDistanceTest, RejectsLengthMismatch) {
  Chunk a = {At(0, 0, 0)}, b = {At(0, 0, 0), At(1, 0, 0)};
  auto r = ChunkDistance(a, b);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("1 vs 2"), std::string::npos);
}

TEST(ChunkDistanceTest, RejectsNegativeOrAllZeroWeights) {
  Chunk a = {At(0, 0, 0)};
  EXPECT_FALSE(ChunkDistance(a, a, {-1.0, 0.25, 0.25}).ok());
  EXPECT_FALSE(ChunkDistance(a, a, {0.0, 0.0, 0.0}).ok());
  EXPECT_FALSE(ChunkDistance(a, a, {NAN, 0.25, 0.25}).ok());
}

// ---- energy score ----

TEST(EnergyScoreTest, AllSamplesEqualToHumanGiveZero) {
  std::mt19937_64 rng(4);
  Chunk h = RandomChunk(rng, 20, 0.3);
  std::vector<Chunk> samples(10, h);
  auto es = EnergyScore(samples, h);
  ASSERT_TRUE(es.ok());
  EXPECT_EQ(es->energy_score, 0.0);
  EXPECT_EQ(es->fit_term, 0.0);
  EXPECT_EQ(es->spread_term, 0.0);
}

TEST(EnergyScoreTest, HandComputedTwoSamplesOneStep) {
  // A1 at x=0, A2 at x=1, H at x=2 (lambda_p = 0.5):
  //   rho(A1,H) = sqrt(0.5*4) = sqrt(2), rho(A2,H) = sqrt(0.5), rho(A1,A2) = sqrt(0.5)
  //   fit = (sqrt(2) + sqrt(0.5)) / 2 = 3/(2 sqrt 2); spread = 2 sqrt(0.5) / (2*2*1) = 1/(2 sqrt 2)
  //   ES = 2/(2 sqrt 2) = 1/sqrt(2)
  std::vector<Chunk> samples = {{At(0, 0, 0)}, {At(1, 0, 0)}};
  Chunk h = {At(2, 0, 0)};
  auto es = EnergyScore(samples, h);
  ASSERT_TRUE(es.ok());
  EXPECT_NEAR(es->fit_term, 3.0 / (2.0 * std::sqrt(2.0)), 1e-15);
  EXPECT_NEAR(es->spread_term, 1.0 / (2.0 * std::sqrt(2.0)), 1e-15);
  EXPECT_NEAR(es->energy_score, 1.0 / std::sqrt(2.0), 1e-15);
}

TEST(EnergyScoreTest, HumanOnOneOfTwoSamplesScoresZero) {
  // H equal to A1: fit = (0 + sqrt(.5)) / 2 and spread = 2 sqrt(.5) / 4, so ES = 0.
  std::vector<Chunk> samples = {{At(0, 0, 0)}, {At(1, 0, 0)}};
  auto es = EnergyScore(samples, {At(0, 0, 0)});
  EXPECT_NEAR(es->energy_score, 0.0, 1e-15);
}

TEST(EnergyScoreTest, InvariantToSampleOrder) {
  std::mt19937_64 rng(5);
  Chunk h = RandomChunk(rng, 20, 0.3);
  std::vector<Chunk> samples;
  for (int i = 0; i < 10; ++i) samples.push_back(RandomChunk(rng, 20, 0.3));
  const double before = EnergyScore(samples, h)->energy_score;
  std::shuffle(samples.begin(), samples.end(), rng);
  EXPECT_NEAR(EnergyScore(samples, h)->energy_score, before, 1e-13);
}

TEST(EnergyScoreTest, MatchesLongDoubleReferenceOnRandomInputs) {
  std::mt19937_64 rng(6);
  const ChunkWeights w;
  for (int trial = 0; trial < 200; ++trial) {
    const double scale = trial % 2 == 0 ? 0.05 : 1.0;
    Chunk h = RandomChunk(rng, 20, scale);
    std::vector<Chunk> samples;
    for (int i = 0; i < 10; ++i) samples.push_back(RandomChunk(rng, 20, scale));
    const double ours = EnergyScore(samples, h, w)->energy_score;
    const long double ref = ReferenceEs(samples, h, w);
    EXPECT_NEAR(ours, static_cast<double>(ref), 1e-9 * std::abs(static_cast<double>(ref)))
        << "trial " << trial;
  }
}

TEST(EnergyScoreTest, DistantHumanTriggersAndNearHumanDoesNot) {
  std::mt19937_64 rng(8);
  std::normal_distribution<double> n(0.0, 0.01);
  Chunk h;
  for (int k = 0; k < 20; ++k) h.push_back(At(0.01 * k, 0, 0));
  std::vector<Chunk> near_samples, far_samples;
  for (int i = 0; i < 10; ++i) {
    Chunk c = h, f = h;
    for (auto& a : c) a.position += Vector3d(n(rng), n(rng), n(rng));
    for (auto& a : f) a.position += Vector3d(3.0 + n(rng), 0, 0);
    near_samples.push_back(c);
    far_samples.push_back(f);
  }
  EXPECT_FALSE(PolicyOodTriggered(EnergyScore(near_samples, h)->energy_score, kDefaultTauP));
  EXPECT_TRUE(PolicyOodTriggered(EnergyScore(far_samples, h)->energy_score, kDefaultTauP));
}

TEST(EnergyScoreTest, TriggerIsStrictlyGreater) {
  EXPECT_FALSE(PolicyOodTriggered(1.2, 1.2));
  EXPECT_TRUE(PolicyOodTriggered(std::nextafter(1.2, 2.0), 1.2));
}

TEST(EnergyScoreTest, OneSampleIsAnError) {
  Chunk h = {At(0, 0, 0)};
  auto es = EnergyScore({h}, h);
  ASSERT_FALSE(es.ok());
  EXPECT_NE(es.status().message().find("N >= 2"), std::string::npos);
}

TEST(EnergyScoreTest, SampleLengthMismatchNamesTheSample) {
  Chunk h = {At(0, 0, 0), At(0, 0, 0)};
  std::vector<Chunk> samples = {h, {At(0, 0, 0)}};
  auto es = EnergyScore(samples, h);
  ASSERT_FALSE(es.ok());
  EXPECT_NE(es.status().message().find("samples[1]"), std::string::npos);
}

TEST(EnergyScoreTest, EmptyHumanChunkIsAnError) { EXPECT_FALSE(EnergyScore({{}, {}}, {}).ok()); }

TEST(EnergyScoreTest, SampleCountAboveTheCapIsAnError) {
  Chunk h = {At(0, 0, 0)};
  std::vector<Chunk> samples(kMaxSamples, h);
  EXPECT_TRUE(EnergyScore(samples, h).ok());
  samples.push_back(h);
  auto es = EnergyScore(samples, h);
  ASSERT_FALSE(es.ok());
  EXPECT_NE(es.status().message().find("at most 256"), std::string::npos) << es.status().message();
}

TEST(EnergyScoreTest, ChunkLengthAboveTheCapIsAnError) {
  Chunk h(kMaxChunkLength + 1, At(0, 0, 0));
  auto es = EnergyScore({h, h}, h);
  ASSERT_FALSE(es.ok());
  EXPECT_NE(es.status().message().find("at most T = 256"), std::string::npos);
}

TEST(EnergyScoreTest, NonFiniteResultIsAnErrorNotANumber) {
  // Actions built by hand, bypassing MakeAction()'s position bound: the distances overflow.
  Chunk h = {At(0, 0, 0)}, far = {At(1e200, 1e200, 1e200)};
  auto es = EnergyScore({h, far}, h);
  ASSERT_FALSE(es.ok());
  EXPECT_NE(es.status().message().find("not finite"), std::string::npos) << es.status().message();
}

}  // namespace
// Quantile: the values numpy.quantile(v, q) gives (its default "linear" method), worked out by
// hand for v = [4, 1, 3, 2] (sorted 1 2 3 4, h = 3q).
TEST(QuantileTest, InterpolatesBetweenOrderStatisticsLikeNumpysDefault) {
  const std::vector<double> v = {4, 1, 3, 2};
  EXPECT_DOUBLE_EQ(*Quantile(v, 0.0), 1.0);
  EXPECT_DOUBLE_EQ(*Quantile(v, 1.0), 4.0);
  EXPECT_DOUBLE_EQ(*Quantile(v, 0.5), 2.5);    // h = 1.5
  EXPECT_DOUBLE_EQ(*Quantile(v, 0.9), 3.7);    // h = 2.7
  EXPECT_DOUBLE_EQ(*Quantile(v, 0.25), 1.75);  // h = 0.75
  const std::vector<double> one = {0.25};
  EXPECT_DOUBLE_EQ(*Quantile(one, 0.99), 0.25);
}

TEST(QuantileTest, RefusesNoValuesNonFiniteValuesAndQOutsideZeroToOne) {
  const std::vector<double> v = {1, 2};
  EXPECT_FALSE(Quantile(std::vector<double>{}, 0.5).ok());
  EXPECT_FALSE(Quantile(v, -0.1).ok());
  EXPECT_FALSE(Quantile(v, 1.5).ok());
  EXPECT_FALSE(Quantile(v, std::nan("")).ok());
  EXPECT_FALSE(Quantile(std::vector<double>{1, std::nan("")}, 0.5).ok());
}

}  // namespace hilumi::math
