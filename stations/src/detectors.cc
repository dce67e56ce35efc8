#include "hilumi/stations/detectors.h"

#include <cmath>
#include <string>

namespace hilumi::stations {

Status PolicyDetector::Validate(const Options& o) {
  if (o.stride == 0) return InvalidArgumentError("policy_stride must be >= 1");
  if (o.chunk_length == 0 || o.chunk_length > math::kMaxChunkLength) {
    return InvalidArgumentError("chunk_length T must be 1.." +
                                std::to_string(math::kMaxChunkLength));
  }
  if (o.samples < 2 || o.samples > math::kMaxSamples) {
    return InvalidArgumentError("num_samples N must be 2.." + std::to_string(math::kMaxSamples));
  }
  if (!std::isfinite(o.tau_p)) return InvalidArgumentError("tau_p must be finite");
  if (o.max_open == 0) return InvalidArgumentError("max_open must be >= 1");
  return math::ValidateWeights(o.weights);
}

bool PolicyDetector::Open(uint64_t t) {
  if (t % options_.stride != 0 || probes_.size() >= options_.max_open) return false;
  probes_.emplace(t, Probe{});
  return true;
}

void PolicyDetector::OnPose(uint64_t t, const math::Action& pose) {
  for (auto it = probes_.begin(); it != probes_.end();) {
    Probe& p = it->second;
    // Probe at t0 takes the poses of frames t0+1 .. t0+T, in order; one that missed a
    // pose (the station recorded, waited for a lease, or the round paused meanwhile) can
    // never complete and is dropped.
    const uint64_t next = it->first + 1 + p.human.size();
    if (p.human.size() < options_.chunk_length && t > next) {
      ++gaps_;
      it = probes_.erase(it);
      continue;
    }
    if (t > it->first && p.human.size() < options_.chunk_length && t == next) {
      p.human.push_back(pose);
    }
    if (p.samples && p.human.size() == options_.chunk_length) {
      Evaluate(it->first, p);
      it = probes_.erase(it);
    } else {
      ++it;
    }
  }
}

void PolicyDetector::OnSamples(uint64_t t, Result<std::vector<math::Chunk>> samples) {
  auto it = probes_.find(t);
  if (it == probes_.end()) return;  // dropped by a Reset meanwhile
  if (!samples.ok()) {
    ++failed_;
    probes_.erase(it);
    return;
  }
  bool sound = samples->size() == options_.samples;
  for (const math::Chunk& c : *samples) sound = sound && c.size() == options_.chunk_length;
  if (!sound) {
    ++bad_replies_;
    probes_.erase(it);
    return;
  }
  it->second.samples = std::move(*samples);
  if (it->second.human.size() == options_.chunk_length) {
    Evaluate(t, it->second);
    probes_.erase(it);
  }
}

void PolicyDetector::Evaluate(uint64_t t, Probe& p) {
  auto es = math::EnergyScore(*p.samples, p.human, options_.weights);
  if (!es.ok()) {
    ++bad_replies_;
    return;
  }
  verdicts_.push_back(
      {t, es->energy_score, math::PolicyOodTriggered(es->energy_score, options_.tau_p)});
}

std::vector<PolicyVerdict> PolicyDetector::TakeVerdicts() {
  std::vector<PolicyVerdict> out;
  out.swap(verdicts_);
  return out;
}

void PolicyDetector::Reset() {
  probes_.clear();
  verdicts_.clear();
}

Status AdvantageDetector::Validate(const Options& o) {
  if (o.stride == 0) return InvalidArgumentError("advantage_stride must be >= 1");
  if (o.horizon_k == 0) return InvalidArgumentError("horizon_k K must be >= 1");
  if (!std::isfinite(o.tau_a)) return InvalidArgumentError("tau_a must be finite");
  return Status::Ok();
}

std::shared_ptr<const msg::Observation> AdvantageDetector::Offer(
    uint64_t t, std::shared_ptr<const msg::Observation> o) {
  const uint64_t k = options_.horizon_k;
  // Kept for a later request at t + K (a multiple of the stride).
  if ((t + k) % options_.stride == 0) kept_.emplace_back(t, o);
  std::shared_ptr<const msg::Observation> earlier;
  if (t >= k && t % options_.stride == 0) {
    while (!kept_.empty() && kept_.front().first < t - k) kept_.pop_front();
    if (!kept_.empty() && kept_.front().first == t - k) {
      earlier = kept_.front().second;
      kept_.pop_front();
    }
  }
  while (!kept_.empty() && kept_.front().first + k < t) kept_.pop_front();
  return earlier;
}

}  // namespace hilumi::stations
