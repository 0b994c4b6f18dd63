# Validation drive of `fact eval`'s baselines (never scored): CorAl's radius bounds and rejected share, and every
# classical method's thresholds, are tuned on these; each edge carries an error of a uniformly drawn class.
name: validation-urban_v
seed: 71
sensor: hdl64
world:
  style: urban
  seed: 71
  length_m: 400
drive:
  speed_mps: 8
  n_scans: 30
  scan_every: 3
registration:
  method: perturbed
  loop_radius_m: 0
