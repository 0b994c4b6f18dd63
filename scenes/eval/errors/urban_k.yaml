# Held-out errors-of-every-class drive at KITTI's own spacing: HDL-64E city, every 10 Hz scan (~0.9 m apart).
name: eval-errors-urban-k
seed: 35
sensor: hdl64
world:
  style: urban
  seed: 35
  length_m: 300
drive:
  speed_mps: 9
  n_scans: 60
  scan_every: 1
registration:
  method: perturbed
  loop_radius_m: 0
