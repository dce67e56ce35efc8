#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "hilumi/inference/backend.h"
#include "test_requests.h"

namespace hilumi::inference {
namespace {

using testing::MakeAdvantageRequest;
using testing::MakePolicyRequest;

void ExpectRefused(const msg::PolicyRequest& r, const std::string& words) {
  const Status s = ValidatePolicyRequest(r);
  ASSERT_FALSE(s.ok()) << "accepted; expected a refusal naming " << words;
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find(words), std::string::npos) << s.message();
}

TEST(ValidatePolicyRequest, AcceptsAWellFormedRequest) {
  EXPECT_TRUE(ValidatePolicyRequest(MakePolicyRequest(60)).ok());
}

TEST(ValidatePolicyRequest, RefusesSampleCountsOutsideTwoToTheLimit) {
  auto r = MakePolicyRequest(60);
  r.num_samples(1);
  ExpectRefused(r, "num_samples must be 2..64, got 1");
  r.num_samples(kMaxSamples + 1);
  ExpectRefused(r, "num_samples");
}

TEST(ValidatePolicyRequest, RefusesZeroOrHugeChunkLength) {
  auto r = MakePolicyRequest(60);
  r.chunk_length(0);
  ExpectRefused(r, "chunk_length");
  r.chunk_length(kMaxChunkLength + 1);
  ExpectRefused(r, "chunk_length");
}

TEST(ValidatePolicyRequest, RefusesNonFinitePose) {
  auto r = MakePolicyRequest(60);
  r.observation().state().position().y(NAN);
  ExpectRefused(r, "observation.state: position py is nan, expected a finite number of metres");
}

// The server applies the system's one pose rule (math::ActionDefect), the
// same that `score energy` and `dataset check` apply.
TEST(ValidatePolicyRequest, RefusesAPositionBeyondTheFrameBound) {
  auto r = MakePolicyRequest(60);
  r.observation().state().position().x(1e300);
  ExpectRefused(r, "observation.state: position px is 1e+300, expected metres within +-1000");
  r = MakePolicyRequest(60);
  r.observation().state().position().z(-1000.5);
  ExpectRefused(r, "position pz is -1000.5");
}

TEST(ValidatePolicyRequest, RefusesANonUnitQuaternionAndGripperOutOfRange) {
  auto r = MakePolicyRequest(60);
  r.observation().state().orientation().w(0.5);
  ExpectRefused(r, "observation.state: quaternion (w,x,y,z) has norm");
  r = MakePolicyRequest(60);
  r.observation().state().gripper(1.5);
  ExpectRefused(r, "observation.state: gripper is 1.5, expected an opening in [0, 1]");
}

TEST(ValidatePolicyRequest, RefusesMissingOrUnknownImages) {
  auto r = MakePolicyRequest(60);
  r.observation().wrist().data().clear();
  ExpectRefused(r, "observation.wrist.data is empty");
  r = MakePolicyRequest(60);
  r.observation().third().encoding("raw");
  ExpectRefused(r, "observation.third.encoding");
  r = MakePolicyRequest(60);
  r.observation().third().width(0);
  ExpectRefused(r, "observation.third declares 0x224");
}

TEST(ValidateAdvantageRequest, ChecksBothObservationsAndTheHorizon) {
  EXPECT_TRUE(ValidateAdvantageRequest(MakeAdvantageRequest(60)).ok());
  auto r = MakeAdvantageRequest(60);
  r.earlier().state().position().x(INFINITY);
  Status s = ValidateAdvantageRequest(r);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("earlier.state"), std::string::npos) << s.message();
  r = MakeAdvantageRequest(60);
  r.horizon_k(0);
  EXPECT_FALSE(ValidateAdvantageRequest(r).ok());
}

}  // namespace
}  // namespace hilumi::inference
