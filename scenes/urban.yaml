# Dense city blocks: buildings both sides, intersections, parked cars. The easy case.
name: urban
seed: 1
sensor: hdl64
world:
  style: urban
  seed: 1
  length_m: 900
drive:
  speed_mps: 9
  n_scans: 200
  scan_every: 4      # HDL-64E at 10 Hz: 3.6 m apart
registration:
  method: gicp
  loop_radius_m: 8
  loop_min_gap: 30
