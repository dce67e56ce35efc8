// Deterministic samples of every IDL type with every field set, from a seed.
// Two processes given the same seed build identical samples, which is what
// the cross-vendor test compares against, byte for byte.
#ifndef HILUMI_TESTS_INTEROP_SAMPLE_FACTORY_H_
#define HILUMI_TESTS_INTEROP_SAMPLE_FACTORY_H_

#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "hilumi/msg/message_traits.h"

namespace hilumi::interop {

class Factory {
 public:
  explicit Factory(uint64_t seed, size_t image_bytes = 60000)
      : rng_(seed), image_bytes_(image_bytes) {}

  double Real() { return std::uniform_real_distribution<double>(-10.0, 10.0)(rng_); }
  uint32_t U32() { return static_cast<uint32_t>(rng_()); }
  uint64_t U64() { return rng_(); }
  int64_t I64() { return static_cast<int64_t>(rng_() >> 1); }
  template <typename E>
  E Enum(int count) {
    return static_cast<E>(rng_() % count);
  }
  std::string Str() {
    std::string s(1 + rng_() % 24, ' ');
    for (char& c : s) c = static_cast<char>('a' + rng_() % 26);
    return s;
  }
  std::vector<uint8_t> Bytes(size_t n) {
    std::vector<uint8_t> b(n);
    for (auto& x : b) x = static_cast<uint8_t>(rng_());
    return b;
  }

  void Fill(msg::Vec3& v) {
    v.x(Real());
    v.y(Real());
    v.z(Real());
  }
  void Fill(msg::Quat& q) {
    q.w(Real());
    q.x(Real());
    q.y(Real());
    q.z(Real());
  }
  void Fill(msg::ActionPose& a) {
    Fill(a.position());
    Fill(a.orientation());
    a.gripper(Real());
  }
  void Fill(msg::ActionChunk& c) {
    c.actions().resize(20);
    for (auto& a : c.actions()) Fill(a);
  }
  void Fill(msg::FrameId& f) {
    f.site(Str());
    f.station(Str());
    f.episode(Str());
    f.frame(U64());
  }
  void Fill(msg::Image& i) {
    i.camera(Str());
    i.encoding("jpeg");
    i.width(224);
    i.height(224);
    i.data(Bytes(image_bytes_));
  }
  void Fill(msg::TriggerInfo& t) {
    t.kind(Enum<msg::TriggerKind>(4));
    t.score(Real());
    t.threshold(Real());
    t.frame(I64());
  }
  void Fill(msg::RequestHeader& h) {
    h.request_id(U64());
    h.incarnation(U64());
    h.client_id(Str());
    h.target_server(Str());
    h.reply_to(Str());
    h.sent_ns(I64());
    h.budget_ms(Real());
    h.round(U32());
  }
  void Fill(msg::ReplyHeader& h) {
    h.request_id(U64());
    h.incarnation(U64());
    h.client_id(Str());
    h.server_id(Str());
    h.code(Enum<msg::ReplyCode>(7));
    h.error(Str());
    h.received_ns(I64());
    h.sent_ns(I64());
  }
  void Fill(msg::Observation& o) {
    Fill(o.id());
    o.task(Str());
    o.capture_ns(I64());
    o.pose_ns(I64());
    Fill(o.wrist());
    Fill(o.third());
    Fill(o.state());
  }
  void Fill(msg::HumanAction& a) {
    Fill(a.id());
    a.pose_ns(I64());
    Fill(a.action());
  }
  void Fill(msg::PolicyRequest& r) {
    Fill(r.header());
    Fill(r.observation());
    r.prompt(Str());
    r.model_version(Str());
    r.num_samples(U32());
    r.chunk_length(U32());
  }
  void Fill(msg::PolicySamples& s) {
    Fill(s.header());
    s.model_version(Str());
    s.chunks().resize(10);
    for (auto& c : s.chunks()) Fill(c);
    s.batch_size(U32());
    s.queue_ms(Real());
    s.model_ms(Real());
  }
  void Fill(msg::AdvantageRequest& r) {
    Fill(r.header());
    Fill(r.earlier());
    Fill(r.current());
    r.horizon_k(U32());
    r.prompt(Str());
    r.model_version(Str());
  }
  void Fill(msg::AdvantageScore& s) {
    Fill(s.header());
    s.model_version(Str());
    s.advantage(Real());
    s.batch_size(U32());
    s.queue_ms(Real());
    s.model_ms(Real());
  }
  void Fill(msg::ServerStatus& s) {
    s.server_id(Str());
    s.host(Str());
    s.backend(Str());
    s.state(Enum<msg::ServerState>(3));
    s.policy_versions({Str(), Str()});
    s.advantage_versions({Str()});
    s.queue_depth(U32());
    s.capacity(U32());
    s.max_batch(U32());
    s.mean_latency_ms(Real());
    s.stamp_ns(I64());
    s.metrics_url(Str());
    s.heartbeat_ms(U32());
  }
  void Fill(msg::StationStatus& s) {
    s.station_key(Str());
    s.site(Str());
    s.station(Str());
    s.operator_id(Str());
    s.state(Enum<msg::StationState>(5));
    s.detail(Str());
    s.round(U32());
    s.stream(Enum<msg::Stream>(3));
    s.frames_recorded(U64());
    s.frames_spooled(U64());
    s.frames_acked(U64());
    s.last_energy_score(Real());
    s.last_advantage(Real());
    s.stamp_ns(I64());
    s.metrics_url(Str());
  }
  void Fill(msg::ModelVersion& m) {
    m.model_version(Str());
    m.kind(Enum<msg::ModelKind>(2));
    m.round(U32());
    m.task(Str());
    m.backend(Str());
    m.uri(Str());
    m.sha256(Str());
    m.tau_p(Real());
    m.tau_a(Real());
    m.created_ns(I64());
  }
  void Fill(msg::OperatorEvent& e) {
    Fill(e.id());
    e.kind(Enum<msg::OperatorEventKind>(5));
    Fill(e.trigger());
    e.message(Str());
    e.stamp_ns(I64());
  }
  void Fill(msg::LeaseRequest& l) {
    Fill(l.header());
    l.site(Str());
    l.station(Str());
    l.stream(Enum<msg::Stream>(3));
    l.round(U32());
    l.frames(U32());
  }
  void Fill(msg::LeaseGrant& l) {
    Fill(l.header());
    l.lease_id(Str());
    l.site(Str());
    l.station(Str());
    l.stream(Enum<msg::Stream>(3));
    l.round(U32());
    l.frames_granted(U32());
    l.expires_ns(I64());
    l.epoch(U64());
  }
  void Fill(msg::LeaseReturn& l) {
    l.lease_id(Str());
    l.site(Str());
    l.station(Str());
    l.round(U32());
    l.frames_used(U32());
    l.frames_returned(U32());
    l.stamp_ns(I64());
  }
  void Fill(msg::SegmentManifest& m) {
    m.segment_id(Str());
    m.lease_id(Str());
    m.site(Str());
    m.station(Str());
    m.episode(Str());
    m.round(U32());
    m.stream(Enum<msg::Stream>(3));
    m.task(Str());
    m.prompt(Str());
    m.frame_count(U32());
    m.start_frame(U64());
    m.byte_size(U64());
    m.sha256(Str());
    m.chunk_count(U32());
    m.chunk_size(U32());
    Fill(m.trigger());
    m.truncated(rng_() % 2 == 1);
    m.start_ns(I64());
    m.end_ns(I64());
    m.reply_to(Str());
  }
  void Fill(msg::SegmentChunk& c) {
    c.segment_id(Str());
    c.index(U32());
    c.offset(U64());
    c.data(Bytes(4096));
    c.crc32c(U32());
  }
  void Fill(msg::SegmentAck& a) {
    a.segment_id(Str());
    a.site(Str());
    a.station(Str());
    a.code(Enum<msg::AckCode>(3));
    a.missing_chunks({U32(), U32(), U32()});
    a.error(Str());
    a.frames_counted(U32());
    a.stamp_ns(I64());
    a.epoch(U64());
    a.chunks_received(U32());
  }
  void Fill(msg::SiteProgress& p) {
    p.site(Str());
    p.budget_advantage(U32());
    p.budget_policy(U32());
    p.leased_advantage(U32());
    p.leased_policy(U32());
    p.done_advantage(U32());
    p.done_policy(U32());
    p.stations(U32());
  }
  void Fill(msg::RoundState& r) {
    r.round(U32());
    r.phase(Enum<msg::RoundPhase>(8));
    r.task(Str());
    r.budget_frames(U32());
    r.done_advantage(U32());
    r.done_policy(U32());
    r.sites().resize(3);
    for (auto& s : r.sites()) Fill(s);
    r.policy_version(Str());
    r.advantage_version(Str());
    r.tau_p(Real());
    r.tau_a(Real());
    r.coordinator_id(Str());
    r.epoch(U64());
    r.stamp_ns(I64());
  }
  void Fill(msg::AdminCommand& c) {
    Fill(c.header());
    c.verb(Str());
    c.args_json(Str());
  }
  void Fill(msg::AdminReply& r) {
    Fill(r.header());
    r.result_json(Str());
  }

  template <typename T>
  T Make() {
    T t;
    Fill(t);
    return t;
  }

 private:
  std::mt19937_64 rng_;
  size_t image_bytes_;
};

}  // namespace hilumi::interop

#endif  // HILUMI_TESTS_INTEROP_SAMPLE_FACTORY_H_
