# Third draw of suburban_f.yaml's recipe with fresh seeds (added 2026-12-17): scored by `make eval` with the others; made
# before the statistics trees were first scored on it, and used to choose nothing.
name: third-errors-suburban-f
seed: 432
sensor: hdl64
world:
  style: suburban
  seed: 432
  length_m: 400
drive:
  speed_mps: 10
  n_scans: 50
  scan_every: 3
registration:
  method: perturbed
  loop_radius_m: 0
