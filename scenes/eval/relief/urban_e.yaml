# Held-out errors-of-every-class drive: urban_e (scenes/eval/errors/urban_e.yaml) with relief on every street
# facade (piers, spandrels, dark panes; docs/EXPERIMENTS.md, 2026-12-17, "Facade relief"). Not in `make eval`.
name: eval-relief-urban-e
seed: 31
sensor: hdl64
world:
  style: urban
  seed: 31
  length_m: 400
  params: {facade_relief: 1.0}
drive:
  speed_mps: 8
  n_scans: 60
  scan_every: 3
registration:
  method: perturbed
  loop_radius_m: 8
  loop_min_gap: 30
