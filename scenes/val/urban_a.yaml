# Validation drive for choosing the shipped model's temperature (fact calibrate): errors of every class
# about a random axis and direction, as scenes/eval/errors (no registration), on seeds no evaluation uses.
name: val-urban-a
seed: 71
sensor: hdl64
world:
  style: urban
  seed: 71
  length_m: 400
drive:
  speed_mps: 8
  n_scans: 60
  scan_every: 3
registration:
  method: perturbed
  loop_radius_m: 0
