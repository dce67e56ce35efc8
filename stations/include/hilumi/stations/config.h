// station.yaml: what `hilumi station --config` reads (docs/station.md has an example).
//
//   host: {id, coordinator_id, fps, status_every_ms, drain_ms}
//   defaults: {any station key}          # applied to every station, then its own keys
//   stations:
//     - site: lab-a
//       station: st1
//       operator: alice
//       prompt: "stack the red cube on the blue cube"
//       stream: auto                     # auto | advantage | policy
//       policy_stride: 10
//       advantage_stride: 10
//       horizon_k: 50                    # K
//       num_samples: 10                  # N
//       chunk_length: 20                 # T
//       lease_frames: 150
//       max_segment_frames: 300
//       action_tail: true                # record the T - 1 poses after each segment
//       pre_roll_frames: 60              # a policy segment begins at its probe's frame
//       request_budget_ms: 1000
//       cue_command: "paplay /usr/share/sounds/freedesktop/stereo/bell.oga"
//       publish_observations: true
//       source: sim                      # sim | replay | capture
//       sim: {seed, ood_share, noise, skill, jpeg_quality, max_episode_frames}
//       replay: recorded/episode_x.hdf5
//       capture: {wrist_camera, third_camera, tracker_bind, tracker_port, max_pose_age_ms,
//                 jpeg_quality}
//       max_pose_jump_m: 0.1
//       spool: {dir, fsync: interval, fsync_interval_ms: 200, min_free_mb: 64, keep_acked}
// Unknown keys and values of the wrong type are errors naming the line (config/yaml.h).
// A station without spool.dir gets "<spool root>/<site>-<station>".
// Threading: free functions.
#ifndef HILUMI_STATIONS_CONFIG_H_
#define HILUMI_STATIONS_CONFIG_H_

#include <yaml-cpp/yaml.h>

#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/stations/station.h"

namespace hilumi::stations {

struct HostConfig {
  HostOptions host;
  std::vector<StationConfig> stations;
};

// Reads the document; spool directories left empty become spool_root/<site>-<station>.
Result<HostConfig> ReadHostConfig(const YAML::Node& root, const std::string& spool_root);

// `count` simulated stations spread round-robin over `sites` ("<site>/sim-000", ...), each
// with its own scene seed and spool directory under spool_root.
std::vector<StationConfig> SimulatedStations(size_t count, const std::vector<std::string>& sites,
                                             const StationConfig& defaults,
                                             const std::string& spool_root);

}  // namespace hilumi::stations

#endif  // HILUMI_STATIONS_CONFIG_H_
