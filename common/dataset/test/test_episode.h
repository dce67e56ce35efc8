// Builds small valid episodes for the dataset tests.
#ifndef HILUMI_DATASET_TEST_TEST_EPISODE_H_
#define HILUMI_DATASET_TEST_TEST_EPISODE_H_

#include <filesystem>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <string>

#include "hilumi/dataset/episode.h"
#include "hilumi/testing/temp_dir.h"

namespace hilumi::dataset::testing {

inline std::vector<uint8_t> TestJpeg(int seed) {
  cv::Mat img(32, 32, CV_8UC3, cv::Scalar(seed * 7 % 255, seed * 13 % 255, 90));
  std::vector<uint8_t> out;
  cv::imencode(".jpg", img, out);
  return out;
}

inline Episode MakeTestEpisode(const std::string& id, size_t frames) {
  Episode e;
  e.meta.episode_id = id;
  e.meta.task = "stack the red cube on the blue cube";
  e.meta.site = "site-a";
  e.meta.station = "st-1";
  e.meta.operator_id = "op-7";
  e.meta.simulated = true;
  for (size_t t = 0; t < frames; ++t) {
    const float x = 0.01f * static_cast<float>(t);
    e.qpos.push_back({x, 0.1f, 0.2f, 1, 0, 0, 0, 0.5f});
    e.action.push_back({x + 0.01f, 0.1f, 0.2f, 1, 0, 0, 0, 0.5f});
    e.timestamp.push_back(1.7e9 + static_cast<double>(t) / 30.0);
    e.frame_id.push_back(static_cast<int64_t>(t));
    e.wrist.push_back(TestJpeg(static_cast<int>(t)));
    e.third.push_back(TestJpeg(static_cast<int>(t) + 100));
  }
  return e;
}

// A fresh empty directory under the test temp dir.
inline std::string FreshDir(const std::string& name) {
  return hilumi::testing::FreshTempDir("dataset_test_" + name);
}

}  // namespace hilumi::dataset::testing

#endif  // HILUMI_DATASET_TEST_TEST_EPISODE_H_
