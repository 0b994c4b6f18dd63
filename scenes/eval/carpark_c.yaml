# Held-out evaluation drive: a car park lap with an HDL-32E, point-to-plane ICP odometry and loop closures.
name: eval-carpark-c
seed: 23
sensor: hdl32
world:
  style: carpark
  seed: 23
  length_m: 500
drive:
  speed_mps: 6
  n_scans: 60
  scan_every: 8
registration:
  method: icp_p2l
  loop_radius_m: 6
  loop_min_gap: 20
