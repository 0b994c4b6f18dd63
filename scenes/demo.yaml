# The demo drive: city blocks (easy), then open road, a sparse car park and a dead-end corridor
# (hard: few or degenerate features), and back along the same road into the city. Streets,
# the car park aisles and the corridor are driven more than once, so loop closures exist.
name: demo
seed: 7
sensor: hdl32
world:
  style: mixed
  seed: 7
  length_m: 1900
  params:
    urban_blocks: [2, 2]
    urban_walk_m: 120
    highway_m: 160
    carpark_walk_m: 150
    corridor_m: 110
    carpark: {size_m: [110, 80]}
drive:
  speed_mps: 10
  n_scans: 360
  scan_every: 10     # HDL-32E at 20 Hz: one scan every 5 m (less at corners)
registration:
  method: gicp
  loop_radius_m: 8
  loop_min_gap: 30
