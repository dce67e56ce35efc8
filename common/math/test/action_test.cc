#include "hilumi/math/action.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <vector>

namespace hilumi::math {
namespace {

using Eigen::AngleAxisd;
using Eigen::Quaterniond;
using Eigen::Vector3d;

TEST(MakeActionTest, AcceptsUnitQuaternionAndKeepsFields) {
  std::vector<double> flat = {0.1, -0.2, 0.3, 1.0, 0.0, 0.0, 0.0, 0.04};
  auto a = MakeAction(flat, "human[0]");
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  EXPECT_EQ(ToFlat(*a), (std::array<double, 8>{0.1, -0.2, 0.3, 1.0, 0.0, 0.0, 0.0, 0.04}));
}

TEST(MakeActionTest, NormalisesQuaternionWithinTolerance) {
  std::vector<double> flat = {0, 0, 0, 1.0005, 0, 0, 0, 0};
  auto a = MakeAction(flat, "x");
  ASSERT_TRUE(a.ok());
  EXPECT_NEAR(a->orientation.norm(), 1.0, 1e-15);
}

TEST(MakeActionTest, RejectsQuaternionOffUnitNormAndNamesInput) {
  std::vector<double> flat = {0, 0, 0, 0.9, 0, 0, 0, 0};
  auto a = MakeAction(flat, "samples[2][5]");
  ASSERT_FALSE(a.ok());
  EXPECT_EQ(a.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(a.status().message().find("samples[2][5]"), std::string::npos);
  EXPECT_NE(a.status().message().find("norm"), std::string::npos);
}

TEST(MakeActionTest, RejectsNanAndInfinity) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  EXPECT_FALSE(MakeAction(std::vector<double>{nan, 0, 0, 1, 0, 0, 0, 0}, "a").ok());
  EXPECT_FALSE(MakeAction(std::vector<double>{0, 0, 0, 1, inf, 0, 0, 0}, "a").ok());
  auto g = MakeAction(std::vector<double>{0, 0, 0, 1, 0, 0, 0, nan}, "h[3]");
  ASSERT_FALSE(g.ok());
  EXPECT_NE(g.status().message().find("gripper"), std::string::npos);
}

TEST(MakeActionTest, GripperMustBeAnOpeningInTheUnitInterval) {
  for (double g : {-5.0, -1e-9, 1.0 + 1e-9, 7.0}) {
    auto a = MakeAction(std::vector<double>{0, 0, 0, 1, 0, 0, 0, g}, "human[4]");
    ASSERT_FALSE(a.ok()) << g;
    EXPECT_NE(a.status().message().find("human[4]: gripper is"), std::string::npos)
        << a.status().message();
    EXPECT_NE(a.status().message().find("expected an opening in [0, 1]"), std::string::npos);
  }
  EXPECT_TRUE(MakeAction(std::vector<double>{0, 0, 0, 1, 0, 0, 0, 0.0}, "a").ok());
  EXPECT_TRUE(MakeAction(std::vector<double>{0, 0, 0, 1, 0, 0, 0, 1.0}, "a").ok());
}

TEST(MakeActionTest, PositionsBeyondOneKilometreAreRefused) {
  // 1e154 squared overflows no double, but summed over coordinates and chunks it can;
  // the bound keeps every chunk distance finite.
  for (double p : {1e154, 1e308, -1000.5}) {
    auto a = MakeAction(std::vector<double>{0, p, 0, 1, 0, 0, 0, 0}, "samples[0][0]");
    ASSERT_FALSE(a.ok()) << p;
    EXPECT_NE(a.status().message().find("position py is"), std::string::npos)
        << a.status().message();
  }
  EXPECT_TRUE(MakeAction(std::vector<double>{1000, -1000, 0, 1, 0, 0, 0, 0}, "a").ok());
}

TEST(ActionDefectTest, EmptyForASoundActionAndOneReasonOtherwise) {
  EXPECT_EQ(ActionDefect(std::vector<double>{0.1, 0.2, 0.3, 0, 1, 0, 0, 0.5}), "");
  EXPECT_EQ(ActionDefect(std::vector<double>{0, 0, 0, 1, 0, 0, 0, 2}),
            "gripper is 2, expected an opening in [0, 1]");
  EXPECT_EQ(ActionDefect(std::vector<double>{0, 0, 0, 0.5, 0, 0, 0, 0}),
            "quaternion (w,x,y,z) has norm 0.5, expected unit norm within 0.001");
}

TEST(MakeActionTest, RejectsWrongLength) {
  auto a = MakeAction(std::vector<double>{0, 0, 0, 1, 0, 0, 0}, "h[0]");
  ASSERT_FALSE(a.ok());
  EXPECT_NE(a.status().message().find("7 numbers"), std::string::npos);
}

TEST(GeodesicTest, IdenticalRotationsAreZero) {
  Quaterniond q(AngleAxisd(0.7, Vector3d(1, 2, 3).normalized()));
  EXPECT_DOUBLE_EQ(GeodesicDistance(q, q), 0.0);
  EXPECT_NEAR(GeodesicDistance(q.toRotationMatrix(), q.toRotationMatrix()), 0.0, 1e-7);
}

TEST(GeodesicTest, HalfTurnIsPi) {
  Quaterniond id = Quaterniond::Identity();
  Quaterniond half(AngleAxisd(std::numbers::pi, Vector3d::UnitZ()));
  EXPECT_NEAR(GeodesicDistance(id, half), std::numbers::pi, 1e-12);
  // The matrix formula's argument rounds below -1 here; the clamp keeps it defined.
  EXPECT_NEAR(GeodesicDistance(id.toRotationMatrix(), half.toRotationMatrix()), std::numbers::pi,
              1e-7);
}

TEST(GeodesicTest, QuaternionSignDoesNotMatter) {
  Quaterniond q(AngleAxisd(1.1, Vector3d::UnitX()));
  Quaterniond minus_q(-q.w(), -q.x(), -q.y(), -q.z());
  Quaterniond r(AngleAxisd(0.2, Vector3d::UnitY()));
  EXPECT_NEAR(GeodesicDistance(q, r), GeodesicDistance(minus_q, r), 1e-14);
}

TEST(GeodesicTest, KnownAngleAboutOneAxis) {
  Quaterniond a(AngleAxisd(0.3, Vector3d::UnitZ()));
  Quaterniond b(AngleAxisd(1.5, Vector3d::UnitZ()));
  EXPECT_NEAR(GeodesicDistance(a, b), 1.2, 1e-14);
}

TEST(GeodesicTest, QuaternionAndMatrixFormsAgreeOnRandomRotations) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> n(0.0, 1.0);
  for (int i = 0; i < 1000; ++i) {
    Quaterniond a(n(rng), n(rng), n(rng), n(rng));
    Quaterniond b(n(rng), n(rng), n(rng), n(rng));
    a.normalize();
    b.normalize();
    EXPECT_NEAR(GeodesicDistance(a, b),
                GeodesicDistance(a.toRotationMatrix(), b.toRotationMatrix()), 1e-7);
  }
}

TEST(GeodesicTest, SmallAnglesKeepPrecision) {
  // arccos loses half the digits near 0; the quaternion form must not.
  Quaterniond a = Quaterniond::Identity();
  Quaterniond b(AngleAxisd(1e-9, Vector3d::UnitY()));
  EXPECT_NEAR(GeodesicDistance(a, b), 1e-9, 1e-20);
}

}  // namespace
}  // namespace hilumi::math
