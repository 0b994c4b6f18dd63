# Third draw of carpark_h.yaml's recipe with fresh seeds (added 2026-12-17): scored by `make eval` with the others; made
# before the statistics trees were first scored on it, and used to choose nothing.
name: third-errors-carpark-h
seed: 434
sensor: hdl32
world:
  style: carpark
  seed: 434
  length_m: 400
drive:
  speed_mps: 6
  n_scans: 50
  scan_every: 8
registration:
  method: perturbed
  loop_radius_m: 0
