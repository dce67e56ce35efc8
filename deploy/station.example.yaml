# An operator station host (hilumi station --config deploy/station.example.yaml).
# Thresholds (tau_P, tau_A) and model versions come from the round the lab admin plans
# (`hilumi admin round plan --tau-p --tau-a`), not from here: tau_A from
# `hilumi train-reference advantage` (kappa_0 / 2 per task), tau_P from
# `hilumi score calibrate` over held-out base episodes (docs/station.md).
host: {id: lab-a-stations, coordinator_id: coordinator, fps: 30, drain_ms: 10000}
defaults:
  operator: field-team
  stream: auto
  spool: {fsync: interval, fsync_interval_ms: 200, min_free_mb: 256}
stations:
  # A real station: wrist camera on /dev/video0, third-person camera over RTSP, the
  # gripper tracker bridge sending JSON datagrams to port 9870.
  # - site: lab-a
  #   station: st1
  #   source: capture
  #   capture: {wrist_camera: "0", third_camera: "rtsp://10.0.0.7/stream", tracker_port: 9870}
  #   cue_command: "paplay /usr/share/sounds/freedesktop/stereo/bell.oga"
  # Two simulated stations (enrol them as lab-a/sim-a and lab-a/sim-b at the coordinator).
  - {site: lab-a, station: sim-a, source: sim, sim: {seed: 1, ood_share: 0.5}}
  - {site: lab-a, station: sim-b, source: sim, sim: {seed: 2, ood_share: 0.5}}
