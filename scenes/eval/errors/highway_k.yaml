# Held-out errors-of-every-class drive at KITTI's own spacing: HDL-64E highway (as KITTI's 01), every 10 Hz scan (~2 m apart).
name: eval-errors-highway-k
seed: 38
sensor: hdl64
world:
  style: highway
  seed: 38
  length_m: 400
drive:
  speed_mps: 20
  n_scans: 60
  scan_every: 1
registration:
  method: perturbed
  loop_radius_m: 0
