# Validation drive of `fact eval`'s baselines (never scored): CorAl's radius bounds and rejected share, and every
# classical method's thresholds, are tuned on these; each edge carries an error of a uniformly drawn class.
name: validation-highway_v
seed: 74
sensor: hdl32
world:
  style: highway
  seed: 74
  length_m: 400
drive:
  speed_mps: 15
  n_scans: 30
  scan_every: 2
registration:
  method: perturbed
  loop_radius_m: 0
