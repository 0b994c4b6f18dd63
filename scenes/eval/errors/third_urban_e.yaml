# Third draw of urban_e.yaml's recipe with fresh seeds (added 2026-12-17): scored by `make eval` with the others; made
# before the statistics trees were first scored on it, and used to choose nothing.
name: third-errors-urban-e
seed: 431
sensor: hdl64
world:
  style: urban
  seed: 431
  length_m: 400
drive:
  speed_mps: 8
  n_scans: 60
  scan_every: 3
registration:
  method: perturbed
  loop_radius_m: 8
  loop_min_gap: 30
