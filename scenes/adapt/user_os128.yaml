# The adaptation test's "user scene": an Ouster OS1-128 drive registered by GICP odometry (no ground truth is
# used): `fact adapt` on it adapts a model trained on Velodyne scans only (scripts/eval_adapt.sh).
name: adapt-user-os128
seed: 81
sensor: os128
world:
  style: urban
  seed: 81
  length_m: 300
drive:
  speed_mps: 8
  n_scans: 40
  scan_every: 4
registration:
  method: gicp
  loop_radius_m: 0
