# The trainer bridge (hilumi trainer-bridge --config deploy/bridge.example.yaml),
# docs/trainer-bridge.md. Relative paths are taken from this file's directory.
bridge:
  id: trainer-bridge                  # its DDS client id and name in the round records
  coordinator_id: coordinator
  task: "stack the red cube on the blue cube"   # the rounds it trains (one bridge per task)
  coordinator_data: /srv/hilumi/data  # the coordinator's --data directory (shared mount)
  base_data: /srv/hilumi/D0           # D_0
  heldout_data: /srv/hilumi/D0_heldout  # base demos not in D_0, for tau_P (reference kind)
  work_dir: /srv/hilumi/bridge        # per-round prepared data, state.json, logs
  registry: /srv/hilumi/models        # registered versions with lineage.json
  admin_token_file: /etc/hilumi/admin-token
  version_prefix: stack               # versions stack/r<r>/policy, stack/r<r>/advantage
  backend: reference                  # the backend servers load the models with
  # tags: {positive: "Advantage: positive", negative: "Advantage: negative"}  # command kind only
training:
  alpha: 0.5          # Mix weight of the new round
  eta: 0.3            # top fraction labelled positive (kappa_0, kappa_r)
  horizon_k: 50       # K
  seed: 1
  tau_p_quantile: 0.99
  # tau_p: 0.16       # a fixed tau_P instead of calibrating one (needed for kind: command)
trainer:
  kind: reference     # or command
  # inside reference, also: neighbours (k, 4), other_label_weight (0.1), and the policy's local
  # correction (docs/reference-models.md) local_neighbours (L, 128; 0 = off) and local_ridge (0.1)
  reference: {advantage_steps: 3000, advantage_batch: 64, advantage_lr: 0.001}
  # command:          # an external trainer, e.g. openpi on the GPU node
  #   advantage: "ssh gpu-1 /opt/train_advantage.sh --data {advantage_manifest} --init {init} --out {out} --scores {scores_out} --lr {lr} --steps {steps}"
  #   policy: "ssh gpu-1 /opt/train_pi05.sh --acbc {acbc_manifest} --init {init} --out {out} --lr {lr} --steps {steps} --batch {batch}"
  #   time_limit_s: 21600
