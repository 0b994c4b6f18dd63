# Held-out evaluation drive (never used for training): city, open road, car park and corridor, HDL-32E,
# real GICP odometry with loop closures. `make eval` simulates it (cached) and scores it.
name: eval-mixed-a
seed: 21
sensor: hdl32
world:
  style: mixed
  seed: 21
  length_m: 950
  params:
    urban_blocks: [2, 2]
    urban_walk_m: 60
    highway_m: 160
    corridor_m: 90
    corridor: {features_per_100m: 3}
drive:
  speed_mps: 10
  n_scans: 90
  scan_every: 8
  start_m: 120
registration:
  method: gicp
  loop_radius_m: 6
  loop_min_gap: 30
