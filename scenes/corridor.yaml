# A long narrow passage between plain walls, driven back and forth: degenerate along its axis.
name: corridor
seed: 5
sensor: hdl32
world:
  style: corridor
  seed: 5
  length_m: 900
  params:
    corridor_length_m: 250
drive:
  speed_mps: 6
  n_scans: 200
  scan_every: 12     # 3.6 m apart
registration:
  method: icp_p2l
  loop_radius_m: 8
  loop_min_gap: 30
