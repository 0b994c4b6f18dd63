# Adaptation test, scored: an OS1-128 drive whose every edge is the ground truth with an error of a uniformly
# drawn class about a random axis and direction (as scenes/eval/errors), on a seed no other set uses.
name: adapt-errors-os128-suburban
seed: 83
sensor: os128
world:
  style: suburban
  seed: 83
  length_m: 300
drive:
  speed_mps: 8
  n_scans: 40
  scan_every: 3
registration:
  method: perturbed
  loop_radius_m: 0
