// The benchmark's samples as the C++ types fastddsgen generates from idl/
// (the same classes hilumi uses as its domain types, and the ones the raw
// Fast DDS program writes through fastddsgen's PubSubTypes).
#ifndef HILUMI_TESTS_BENCH_TRANSPORT_BENCH_PAYLOAD_H_
#define HILUMI_TESTS_BENCH_TRANSPORT_BENCH_PAYLOAD_H_

#include <string>

#include "bench_util.h"
#include "hilumi/inference.h"

namespace hilumi::bench {

inline msg::Image MakeImage(const char* camera, size_t bytes, uint32_t seed) {
  msg::Image image;
  image.camera(camera);
  image.encoding(bytes == 224 * 224 * 3 ? "rgb8" : "jpeg");
  image.width(224);
  image.height(224);
  image.data(ImageData(bytes, seed));
  return image;
}

// An observation of two images of `image_bytes` each (~40 KB for jpeg20k).
inline msg::Observation MakeObservation(size_t image_bytes) {
  msg::Observation o;
  o.id().site("site-a");
  o.id().station("st-01");
  o.id().episode("ep-0001");
  o.id().frame(0);
  o.task("stack-cube");
  o.capture_ns(1);
  o.pose_ns(1);
  o.wrist(MakeImage("wrist", image_bytes, 7));
  o.third(MakeImage("third", image_bytes, 13));
  o.state().position().x(0.1);
  o.state().position().y(0.2);
  o.state().position().z(0.3);
  o.state().orientation().w(1.0);
  o.state().gripper(0.5);
  return o;
}

inline msg::PolicyRequest MakePolicyRequest(size_t image_bytes) {
  msg::PolicyRequest r;
  r.observation(MakeObservation(image_bytes));
  r.prompt("stack the cube Advantage: positive");
  r.model_version("r3");
  r.num_samples(kReplyChunks);
  r.chunk_length(kReplyChunkLength);
  r.header().client_id("bench-client");
  r.header().target_server("bench-server");
  r.header().budget_ms(2000);
  return r;
}

// 10 chunks x 20 actions x 8 doubles (~13 KB serialised with the header).
inline msg::PolicySamples MakePolicySamples() {
  msg::PolicySamples s;
  s.model_version("r3");
  s.chunks().resize(kReplyChunks);
  double v = 0.001;
  for (auto& chunk : s.chunks()) {
    chunk.actions().resize(kReplyChunkLength);
    for (auto& a : chunk.actions()) {
      a.position().x(v);
      a.position().y(v * 2);
      a.position().z(v * 3);
      a.orientation().w(1.0);
      a.orientation().x(0.0);
      a.orientation().y(0.0);
      a.orientation().z(0.0);
      a.gripper(0.5);
      v += 0.001;
    }
  }
  s.batch_size(1);
  s.queue_ms(0);
  s.model_ms(0);
  return s;
}

}  // namespace hilumi::bench

#endif  // HILUMI_TESTS_BENCH_TRANSPORT_BENCH_PAYLOAD_H_
