# Held-out errors-of-every-class drive: HDL-32E car park, ~2.4 m between scans (see urban_e.yaml).
name: eval-errors-carpark-h
seed: 34
sensor: hdl32
world:
  style: carpark
  seed: 34
  length_m: 400
drive:
  speed_mps: 6
  n_scans: 50
  scan_every: 8
registration:
  method: perturbed
  loop_radius_m: 0
