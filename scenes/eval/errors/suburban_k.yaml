# Held-out errors-of-every-class drive at KITTI's own spacing: HDL-64E suburb, every 10 Hz scan (~1.2 m apart).
name: eval-errors-suburban-k
seed: 36
sensor: hdl64
world:
  style: suburban
  seed: 36
  length_m: 300
drive:
  speed_mps: 12
  n_scans: 60
  scan_every: 1
registration:
  method: perturbed
  loop_radius_m: 0
