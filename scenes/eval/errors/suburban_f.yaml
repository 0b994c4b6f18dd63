# Held-out errors-of-every-class drive: HDL-64E suburb, ~3 m between scans (see urban_e.yaml).
name: eval-errors-suburban-f
seed: 32
sensor: hdl64
world:
  style: suburban
  seed: 32
  length_m: 400
drive:
  speed_mps: 10
  n_scans: 50
  scan_every: 3
registration:
  method: perturbed
  loop_radius_m: 0
