# Held-out evaluation drive: sparse highway with an HDL-64E, GICP odometry.
name: eval-highway-b
seed: 22
sensor: hdl64
world:
  style: highway
  seed: 22
  length_m: 700
drive:
  speed_mps: 14
  n_scans: 60
  scan_every: 4
registration:
  method: gicp
  loop_radius_m: 0
