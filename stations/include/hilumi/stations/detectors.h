// The two HIL-UMI detectors as a station runs them online (SPEC.md).
//
// Policy OOD (PolicyDetector): at every frame t with t % policy_stride == 0 the station asks
// the pool for N chunks of T actions at o_t. The human chunk is
//   H_t = (a_t, ..., a_{t+T-1}) with a_k = the human's pose at frame k+1,
// i.e. the poses of frames t+1 .. t+T (the dataset's action convention: a frame's action is
// the next pose). H_t is complete once the pose of frame t+T has arrived; the samples may
// come before or after that. When both are there, ES(H_t) is computed here and the trigger
// is ES > tau_P. A probe whose samples never come (the request failed) is dropped and
// counted; so is one that missed a pose of its chunk (the station skips the detector while
// it records or waits for a lease); an episode boundary (Reset) drops every open probe.
//
// Advantage (AdvantageDetector): for t >= K with t % advantage_stride == 0 the station asks
// for A_t = f(o_{t-K}, o_t, c); the trigger is A_t < tau_A. The detector keeps only the
// observations that a later request will need as o_{t-K} (frames f with (f + K) %
// advantage_stride == 0), so it holds at most K / advantage_stride + 1 of them.
// Threading: one thread at a time (the station's tick).
#ifndef HILUMI_STATIONS_DETECTORS_H_
#define HILUMI_STATIONS_DETECTORS_H_

#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <optional>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/inference.h"
#include "hilumi/math/energy_score.h"

namespace hilumi::stations {

struct PolicyVerdict {
  uint64_t frame = 0;  // t of the probe
  double energy_score = 0;
  bool triggered = false;
};

class PolicyDetector {
 public:
  struct Options {
    uint32_t stride = 10;        // policy_stride, frames between requests
    uint32_t chunk_length = 20;  // T
    uint32_t samples = 10;       // N
    double tau_p = 1.2;
    math::ChunkWeights weights;
    size_t max_open = 8;  // probes waiting at once; a request is not made beyond it
  };
  static Status Validate(const Options& options);
  explicit PolicyDetector(Options options) : options_(options) {}

  // Whether to ask the pool at frame t (and if so, the probe is opened).
  bool Open(uint64_t t);
  // The pose of frame t (after any Open(t)).
  void OnPose(uint64_t t, const math::Action& pose);
  // The pool's answer for the probe at t; an error drops the probe. Chunks of the wrong
  // shape or with unsound actions drop it too (counted as bad_replies).
  void OnSamples(uint64_t t, Result<std::vector<math::Chunk>> samples);
  // Verdicts of the probes that became complete since the last call, oldest first.
  std::vector<PolicyVerdict> TakeVerdicts();
  void Reset();  // episode boundary
  void set_tau_p(double tau_p) { options_.tau_p = tau_p; }

  uint64_t failed() const { return failed_; }
  uint64_t bad_replies() const { return bad_replies_; }
  uint64_t gaps() const { return gaps_; }  // probes dropped because a pose was missed
  size_t open() const { return probes_.size(); }
  const Options& options() const { return options_; }

 private:
  struct Probe {
    std::optional<std::vector<math::Chunk>> samples;
    math::Chunk human;
  };
  void Evaluate(uint64_t t, Probe& p);
  Options options_;
  std::map<uint64_t, Probe> probes_;
  std::vector<PolicyVerdict> verdicts_;
  uint64_t failed_ = 0, bad_replies_ = 0, gaps_ = 0;
};

class AdvantageDetector {
 public:
  struct Options {
    uint32_t stride = 10;     // advantage_stride
    uint32_t horizon_k = 50;  // K
    double tau_a = 0.0;
  };
  static Status Validate(const Options& options);
  explicit AdvantageDetector(Options options) : options_(options) {}

  // Offers o_t; returns o_{t-K} when a request is due at t (the caller sends both).
  std::shared_ptr<const msg::Observation> Offer(uint64_t t,
                                                std::shared_ptr<const msg::Observation> o);
  bool Triggered(double advantage) const { return advantage < options_.tau_a; }
  void Reset() { kept_.clear(); }
  void set_tau_a(double tau_a) { options_.tau_a = tau_a; }
  size_t kept() const { return kept_.size(); }
  const Options& options() const { return options_; }

 private:
  Options options_;
  std::deque<std::pair<uint64_t, std::shared_ptr<const msg::Observation>>> kept_;
};

}  // namespace hilumi::stations

#endif  // HILUMI_STATIONS_DETECTORS_H_
