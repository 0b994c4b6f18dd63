# Open road with guard rails and sparse poles, out and back round turnaround loops:
# degenerate along the road.
name: highway
seed: 3
sensor: hdl64
world:
  style: highway
  seed: 3
  length_m: 2400
  params:
    road_length_m: 800
drive:
  speed_mps: 20
  n_scans: 160
  scan_every: 5      # 10 m apart at 72 km/h
registration:
  method: gicp
  loop_radius_m: 12
  loop_min_gap: 20
