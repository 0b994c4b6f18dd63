# Held-out errors-of-every-class drive at KITTI's own spacing: HDL-64E mixed streets, every 10 Hz scan (~1 m apart).
name: eval-errors-mixed-k
seed: 37
sensor: hdl64
world:
  style: mixed
  seed: 37
  length_m: 300
drive:
  speed_mps: 10
  n_scans: 60
  scan_every: 1
registration:
  method: perturbed
  loop_radius_m: 0
