#include "plot.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>

#include "hilumi/testing/temp_dir.h"

namespace hilumi::cli {
namespace {

TEST(Plot, WritesAPngWithOnePanelPerSeries) {
  const std::string path = hilumi::testing::TempPath("plot_test.png");
  std::vector<double> a = {0.1, 0.2, NAN, 0.4, 0.3}, b = {NAN, NAN, 0.5, 0.1, 0.2};
  ASSERT_TRUE(WritePlot(path, "t", {{"a", a, 0.25, "tau", {3}}, {"b", b, 0.2, "tau", {}}}).ok());
  const cv::Mat img = cv::imread(path);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.cols, 1000);
  EXPECT_EQ(img.rows, 40 + 2 * (260 + 50));
}

TEST(Plot, NoPanelsIsAnError) { EXPECT_FALSE(WritePlot("/tmp/x.png", "t", {}).ok()); }

TEST(Plot, UnwritablePathIsAnError) {
  EXPECT_FALSE(WritePlot("/nonexistent/dir/x.png", "t", {{"a", {1, 2}, 1, "", {}}}).ok());
}

}  // namespace
}  // namespace hilumi::cli
