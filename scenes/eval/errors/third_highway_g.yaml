# Third draw of highway_g.yaml's recipe with fresh seeds (added 2026-12-17): scored by `make eval` with the others; made
# before the statistics trees were first scored on it, and used to choose nothing.
name: third-errors-highway-g
seed: 433
sensor: hdl64
world:
  style: highway
  seed: 433
  length_m: 500
drive:
  speed_mps: 20
  n_scans: 50
  scan_every: 2
registration:
  method: perturbed
  loop_radius_m: 0
