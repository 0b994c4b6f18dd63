# A whole-sequence scene at KITTI odometry 00's scale (4,541 scans over ~3.7 km, many revisits): 4,500 HDL-32E
# scans ~0.83 m apart on a random walk through a 4 x 3 block city, so streets are driven again and again and loop
# closures are many. The viewer's scale benchmark (scripts/bench_viewer.py --scale) opens it; ~2 GB of scans.
name: sequence
seed: 11
sensor: hdl32
world:
  style: urban
  seed: 11
  length_m: 4100
drive:
  speed_mps: 8.3
  n_scans: 4500
  scan_every: 2          # HDL-32E at 20 Hz: a scan every 0.1 s, as KITTI's 10 Hz sweeps
  start_m: 20
registration:
  method: gicp
  loop_radius_m: 6
  loop_min_gap: 100
