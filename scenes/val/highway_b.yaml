# Validation drive for choosing the shipped model's temperature (fact calibrate): errors of every class
# about a random axis and direction, as scenes/eval/errors (no registration), on seeds no evaluation uses.
name: val-highway-b
seed: 77
sensor: hdl32
world:
  style: highway
  seed: 77
  length_m: 600
drive:
  speed_mps: 14
  n_scans: 50
  scan_every: 6
registration:
  method: perturbed
  loop_radius_m: 0
