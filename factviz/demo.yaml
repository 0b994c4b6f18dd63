# The demo drive (188 scans, ~510 m): a few city streets (easy), then a sparse open road, a small
# car park and a dead-end corridor (hard: few or degenerate features), back out of the corridor and
# through the car park again, so the car park (and the corridor's end) give loop closures. The car
# turns like a road car (fact.sim.drive.DriveLimits: 6 m radius, <= 0.6 rad/s, <= 2.5 m/s^2 lateral).
# Real GICP odometry slides along the open road and the corridor: ~9 % of the ~200 edges are in
# classes 3-4 and ~12 % in classes 1-2 (simulator 3). Loops are found without ground truth (odometry
# and place recognition; none at degenerate scans). Odometry is chained, so one bad edge bends the
# rest of the drive: the estimated map is visibly broken until it is fixed.
name: demo
seed: 5
sensor: hdl32
world:
  style: mixed
  seed: 5
  length_m: 950          # one lap of the route; the drive covers only part of it
  params:
    urban_blocks: [2, 2]
    urban_walk_m: 60
    highway_m: 140
    carpark_walk_m: 0
    corridor_m: 80
    urban: {block_m: [50, 80]}
    highway: {lane_offset_m: 3.0, median_barrier: false, pole_spacing_m: 100, roadside_per_km: 0}
    carpark: {size_m: [50, 30]}
    corridor: {features_per_100m: 2}
drive:
  speed_mps: 10
  n_scans: 188
  scan_every: 8          # HDL-32E at 20 Hz: one scan every 0.4 s (~4 m on the open road, less in turns)
  start_m: 148.8         # ~70 m of city before the open road
registration:
  method: gicp
  loop_radius_m: 6
  loop_min_gap: 30
