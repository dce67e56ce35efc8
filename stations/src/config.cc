#include "hilumi/stations/config.h"

#include <cstdio>

#include "hilumi/config/yaml.h"

namespace hilumi::stations {
namespace {

Status ReadStation(const YAML::Node& n, const std::string& where, StationConfig* c) {
  if (!n || n.IsNull()) return Status::Ok();
  HILUMI_RETURN_IF_ERROR(config::OnlyKeys(n, where,
                                          {"site",
                                           "station",
                                           "operator",
                                           "prompt",
                                           "stream",
                                           "policy_stride",
                                           "advantage_stride",
                                           "horizon_k",
                                           "num_samples",
                                           "chunk_length",
                                           "lease_frames",
                                           "max_segment_frames",
                                           "action_tail",
                                           "pre_roll_frames",
                                           "request_budget_ms",
                                           "cue_command",
                                           "publish_observations",
                                           "source",
                                           "sim",
                                           "replay",
                                           "spool",
                                           "capture",
                                           "max_pose_jump_m"}));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "site", &c->site, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "station", &c->station, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "operator", &c->operator_id, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "prompt", &c->prompt, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "stream", &c->stream, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "policy_stride", &c->policy_stride, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "advantage_stride", &c->advantage_stride, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "horizon_k", &c->horizon_k, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "num_samples", &c->num_samples, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "chunk_length", &c->chunk_length, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "lease_frames", &c->lease_frames, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "max_segment_frames", &c->max_segment_frames, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "action_tail", &c->action_tail, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "pre_roll_frames", &c->pre_roll_frames, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "request_budget_ms", &c->request_budget_ms, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "max_pose_jump_m", &c->max_pose_jump_m, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "cue_command", &c->cue_command, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "publish_observations", &c->publish_observations, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "source", &c->source, where));
  HILUMI_RETURN_IF_ERROR(config::Get(n, "replay", &c->replay_path, where));
  if (c->replay_path.size() && !n["source"]) c->source = "replay";
  const YAML::Node sim = n["sim"];
  const std::string sw = where + ".sim";
  HILUMI_RETURN_IF_ERROR(config::OnlyKeys(
      sim, sw, {"seed", "ood_share", "noise", "skill", "jpeg_quality", "max_episode_frames"}));
  HILUMI_RETURN_IF_ERROR(config::Get(sim, "seed", &c->sim.seed, sw));
  HILUMI_RETURN_IF_ERROR(config::Get(sim, "ood_share", &c->sim.ood_share, sw));
  HILUMI_RETURN_IF_ERROR(config::Get(sim, "noise", &c->sim.noise, sw));
  HILUMI_RETURN_IF_ERROR(config::Get(sim, "skill", &c->sim.skill, sw));
  HILUMI_RETURN_IF_ERROR(config::Get(sim, "jpeg_quality", &c->sim.jpeg_quality, sw));
  HILUMI_RETURN_IF_ERROR(config::Get(sim, "max_episode_frames", &c->sim.max_episode_frames, sw));
  const YAML::Node cap = n["capture"];
  const std::string cw = where + ".capture";
  HILUMI_RETURN_IF_ERROR(
      config::OnlyKeys(cap, cw,
                       {"wrist_camera", "third_camera", "tracker_bind", "tracker_port",
                        "max_pose_age_ms", "max_frame_age_ms", "jpeg_quality"}));
  HILUMI_RETURN_IF_ERROR(config::Get(cap, "wrist_camera", &c->capture.wrist_camera, cw));
  HILUMI_RETURN_IF_ERROR(config::Get(cap, "third_camera", &c->capture.third_camera, cw));
  HILUMI_RETURN_IF_ERROR(config::Get(cap, "tracker_bind", &c->capture.tracker_bind, cw));
  HILUMI_RETURN_IF_ERROR(config::Get(cap, "tracker_port", &c->capture.tracker_port, cw));
  HILUMI_RETURN_IF_ERROR(config::Get(cap, "max_pose_age_ms", &c->capture.max_pose_age_ms, cw));
  HILUMI_RETURN_IF_ERROR(config::Get(cap, "max_frame_age_ms", &c->capture.max_frame_age_ms, cw));
  HILUMI_RETURN_IF_ERROR(config::Get(cap, "jpeg_quality", &c->capture.jpeg_quality, cw));
  if (cap && !n["source"]) c->source = "capture";
  const YAML::Node spool = n["spool"];
  const std::string pw = where + ".spool";
  HILUMI_RETURN_IF_ERROR(config::OnlyKeys(
      spool, pw, {"dir", "fsync", "fsync_interval_ms", "min_free_mb", "keep_acked"}));
  HILUMI_RETURN_IF_ERROR(config::Get(spool, "dir", &c->spool.dir, pw));
  std::string fsync = FsyncPolicyName(c->spool.fsync);
  HILUMI_RETURN_IF_ERROR(config::Get(spool, "fsync", &fsync, pw));
  auto policy = ParseFsyncPolicy(fsync);
  if (!policy.ok()) return policy.status().WithContext(pw);
  c->spool.fsync = *policy;
  HILUMI_RETURN_IF_ERROR(config::Get(spool, "fsync_interval_ms", &c->spool.fsync_interval_ms, pw));
  uint64_t free_mb = c->spool.min_free_bytes >> 20;
  HILUMI_RETURN_IF_ERROR(config::Get(spool, "min_free_mb", &free_mb, pw));
  if (free_mb > (uint64_t{1} << 40)) return InvalidArgumentError(pw + ".min_free_mb is too large");
  c->spool.min_free_bytes = free_mb << 20;
  HILUMI_RETURN_IF_ERROR(config::Get(spool, "keep_acked", &c->spool.keep_acked, pw));
  return Status::Ok();
}

}  // namespace

Result<HostConfig> ReadHostConfig(const YAML::Node& root, const std::string& spool_root) {
  HILUMI_RETURN_IF_ERROR(config::OnlyKeys(root, "config", {"host", "defaults", "stations"}));
  HostConfig out;
  const YAML::Node host = root["host"];
  HILUMI_RETURN_IF_ERROR(config::OnlyKeys(
      host, "host", {"id", "coordinator_id", "fps", "status_every_ms", "drain_ms"}));
  HILUMI_RETURN_IF_ERROR(config::Get(host, "id", &out.host.host_id, "host"));
  HILUMI_RETURN_IF_ERROR(config::Get(host, "coordinator_id", &out.host.coordinator_id, "host"));
  HILUMI_RETURN_IF_ERROR(config::Get(host, "fps", &out.host.fps, "host"));
  HILUMI_RETURN_IF_ERROR(config::Get(host, "status_every_ms", &out.host.status_every_ms, "host"));
  HILUMI_RETURN_IF_ERROR(config::Get(host, "drain_ms", &out.host.drain_ms, "host"));
  StationConfig defaults;
  HILUMI_RETURN_IF_ERROR(ReadStation(root["defaults"], "defaults", &defaults));
  const YAML::Node list = root["stations"];
  if (!list || !list.IsSequence() || list.size() == 0) {
    return InvalidArgumentError("config: 'stations' must be a list of at least one station");
  }
  for (size_t i = 0; i < list.size(); ++i) {
    StationConfig c = defaults;
    const std::string where = "stations[" + std::to_string(i) + "]";
    HILUMI_RETURN_IF_ERROR(ReadStation(list[i], where, &c));
    if (c.spool.dir.empty()) c.spool.dir = spool_root + "/" + c.site + "-" + c.station;
    const Status valid = ValidateStationConfig(c);
    if (!valid.ok()) return valid.WithContext(where);
    out.stations.push_back(std::move(c));
  }
  return out;
}

std::vector<StationConfig> SimulatedStations(size_t count, const std::vector<std::string>& sites,
                                             const StationConfig& defaults,
                                             const std::string& spool_root) {
  std::vector<StationConfig> out;
  for (size_t i = 0; i < count; ++i) {
    StationConfig c = defaults;
    c.site = sites[i % sites.size()];
    char name[32];
    std::snprintf(name, sizeof name, "sim-%03zu", i / sites.size());
    c.station = name;
    c.source = "sim";
    c.sim.seed = defaults.sim.seed + i;
    c.spool.dir = spool_root + "/" + c.site + "-" + c.station;
    out.push_back(std::move(c));
  }
  return out;
}

}  // namespace hilumi::stations
