# A large flat car park with few parked cars and light poles: sparse features.
name: carpark
seed: 4
sensor: hdl32
world:
  style: carpark
  seed: 4
  length_m: 900
  params:
    occupancy: 0.15
drive:
  speed_mps: 5
  n_scans: 200
  scan_every: 16     # 4 m apart
registration:
  method: icp_p2l
  loop_radius_m: 8
  loop_min_gap: 30
