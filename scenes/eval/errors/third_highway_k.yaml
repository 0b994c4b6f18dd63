# Third draw of highway_k.yaml's recipe with fresh seeds (added 2026-12-17): scored by `make eval` with the others; made
# before the statistics trees were first scored on it, and used to choose nothing.
name: third-errors-highway-k
seed: 438
sensor: hdl64
world:
  style: highway
  seed: 438
  length_m: 400
drive:
  speed_mps: 20
  n_scans: 60
  scan_every: 1
registration:
  method: perturbed
  loop_radius_m: 0
