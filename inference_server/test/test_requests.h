// Requests for the inference tests: a valid policy / advantage request built
// from two small real JPEG frames, which each test then spoils in one way.
#ifndef HILUMI_INFERENCE_TEST_TEST_REQUESTS_H_
#define HILUMI_INFERENCE_TEST_TEST_REQUESTS_H_

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "hilumi/inference.h"

namespace hilumi::inference::testing {

inline std::vector<uint8_t> Jpeg(int shade) {
  cv::Mat img(224, 224, CV_8UC3, cv::Scalar(shade, 255 - shade, 128));
  cv::rectangle(img, cv::Rect(40 + shade % 50, 60, 50, 50), cv::Scalar(0, 0, 255), cv::FILLED);
  std::vector<uint8_t> out;
  cv::imencode(".jpg", img, out);
  return out;
}

inline msg::Observation MakeObservation(uint64_t frame, const std::string& station = "st-1") {
  msg::Observation o;
  o.id().site("lab-a");
  o.id().station(station);
  o.id().episode("ep-1");
  o.id().frame(frame);
  o.task("stack-cube");
  for (msg::Image* image : {&o.wrist(), &o.third()}) {
    image->camera(image == &o.wrist() ? "wrist" : "third");
    image->encoding("jpeg");
    image->width(224);
    image->height(224);
    image->data(Jpeg(static_cast<int>(frame % 200) + (image == &o.wrist() ? 0 : 30)));
  }
  o.state().position().x(0.1);
  o.state().position().y(0.2);
  o.state().position().z(0.3);
  o.state().orientation().w(1.0);
  o.state().gripper(0.5);
  return o;
}

inline msg::PolicyRequest MakePolicyRequest(uint64_t frame, const std::string& version = "v1") {
  msg::PolicyRequest r;
  r.observation(MakeObservation(frame));
  r.prompt("stack the red cube on the blue cube Advantage: positive");
  r.model_version(version);
  r.num_samples(10);
  r.chunk_length(20);
  return r;
}

inline msg::AdvantageRequest MakeAdvantageRequest(uint64_t frame,
                                                  const std::string& version = "a1") {
  msg::AdvantageRequest r;
  r.earlier(MakeObservation(frame - 50));
  r.current(MakeObservation(frame));
  r.horizon_k(50);
  r.prompt("stack the red cube on the blue cube");
  r.model_version(version);
  return r;
}

}  // namespace hilumi::inference::testing

#endif  // HILUMI_INFERENCE_TEST_TEST_REQUESTS_H_
