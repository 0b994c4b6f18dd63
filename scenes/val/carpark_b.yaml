# Validation drive for choosing the shipped model's temperature (fact calibrate): errors of every class
# about a random axis and direction, as scenes/eval/errors (no registration), on seeds no evaluation uses.
name: val-carpark-b
seed: 78
sensor: hdl64
world:
  style: carpark
  seed: 78
  length_m: 600
drive:
  speed_mps: 6
  n_scans: 50
  scan_every: 4
registration:
  method: perturbed
  loop_radius_m: 0
