# A few scans around one city block, for tests.
name: tiny
seed: 0
sensor: hdl32
world:
  style: urban
  seed: 0
  length_m: 150
drive:
  speed_mps: 8
  n_scans: 8
  scan_every: 5      # 2 m apart
registration:
  method: gicp
  loop_radius_m: 8
  loop_min_gap: 2      # scans 4 m apart: within what the place recogniser confirms
