# Validation drive for choosing the shipped model's temperature (fact calibrate): errors of every class
# about a random axis and direction, as scenes/eval/errors (no registration), on seeds no evaluation uses.
name: val-mixed-a
seed: 76
sensor: hdl64
world:
  style: mixed
  seed: 76
  length_m: 600
drive:
  speed_mps: 10
  n_scans: 60
  scan_every: 3
registration:
  method: perturbed
  loop_radius_m: 0
