#include "hilumi/models/features.h"

#include <gtest/gtest.h>

#include "hilumi/sim/renderer.h"
#include "hilumi/sim/world.h"

namespace hilumi::models {
namespace {

Eigen::VectorXd FeaturesOf(const sim::WorldState& s) {
  sim::Renderer r;
  sim::World w;
  const auto wrist = sim::EncodeJpeg(r.RenderWrist(s));
  const auto third = sim::EncodeJpeg(r.RenderThird(s));
  return *ObservationFeatures(wrist, third, {0, 0, 0.1f, 1, 0, 0, 0, 1});
}

TEST(Features, HaveTheDocumentedSizeAndAreDeterministic) {
  sim::World w;
  w.Reset(1, {});
  const Eigen::VectorXd a = FeaturesOf(w.state());
  EXPECT_EQ(a.size(), kFeatureSize);
  EXPECT_EQ(a, FeaturesOf(w.state()));
}

TEST(Features, RedCentroidInThirdViewMovesWithTheCube) {
  sim::World w;
  w.Reset(1, {});
  sim::WorldState s = w.state();
  const int red_x = kPerCamera + 1;  // third view, red class, mean x
  const double before = FeaturesOf(s)[red_x];
  s.blocks[0].center.x() += 0.05;
  EXPECT_GT(FeaturesOf(s)[red_x], before + 0.05);
}

TEST(Features, DistractorShowsUpInTheYellowClass) {
  sim::World plain, busy;
  plain.Reset(4, {});
  busy.Reset(4, sim::Situations{.distractor = true});
  const int yellow_mass = kPerCamera + 3;  // third view, class 1 (yellow), fraction
  EXPECT_LT(FeaturesOf(plain.state())[yellow_mass], 0.001);
  EXPECT_GT(FeaturesOf(busy.state())[yellow_mass], 0.005);
}

TEST(Features, UndecodableImageIsNamed) {
  const std::vector<uint8_t> junk(100, 7);
  auto f = ObservationFeatures(junk, junk, {0, 0, 0, 1, 0, 0, 0, 0});
  ASSERT_FALSE(f.ok());
  EXPECT_NE(f.status().message().find("wrist image"), std::string::npos);
}

TEST(PromptEmbedding, IsUnitLengthCaseInsensitiveAndDistinguishesTasks) {
  const Eigen::VectorXd a = PromptEmbedding("Stack the red cube");
  EXPECT_NEAR(a.norm(), 1.0, 1e-12);
  EXPECT_EQ(a, PromptEmbedding("stack THE red cube"));
  EXPECT_NE(a, PromptEmbedding("wipe the table"));
}

TEST(FeatureBlocks, CoverTheLayout) {
  EXPECT_EQ(BlockOf(0), FeatureBlock::kColourMoments);
  EXPECT_EQ(BlockOf(3 * kColourClasses), FeatureBlock::kThumbnail);
  EXPECT_EQ(BlockOf(kPerCamera), FeatureBlock::kColourMoments);
  EXPECT_EQ(BlockOf(kProprioOffset), FeatureBlock::kProprio);
}

}  // namespace
}  // namespace hilumi::models
