# Held-out errors-of-every-class drive: HDL-64E highway, ~4 m between scans (see urban_e.yaml).
name: eval-errors-highway-g
seed: 33
sensor: hdl64
world:
  style: highway
  seed: 33
  length_m: 500
drive:
  speed_mps: 20
  n_scans: 50
  scan_every: 2
registration:
  method: perturbed
  loop_radius_m: 0
