# Third draw of suburban_k.yaml's recipe with fresh seeds (added 2026-12-17): scored by `make eval` with the others; made
# before the statistics trees were first scored on it, and used to choose nothing.
name: third-errors-suburban-k
seed: 436
sensor: hdl64
world:
  style: suburban
  seed: 436
  length_m: 300
drive:
  speed_mps: 12
  n_scans: 60
  scan_every: 1
registration:
  method: perturbed
  loop_radius_m: 0
