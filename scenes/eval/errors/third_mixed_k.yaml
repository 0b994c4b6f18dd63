# Third draw of mixed_k.yaml's recipe with fresh seeds (added 2026-12-17): scored by `make eval` with the others; made
# before the statistics trees were first scored on it, and used to choose nothing.
name: third-errors-mixed-k
seed: 437
sensor: hdl64
world:
  style: mixed
  seed: 437
  length_m: 300
drive:
  speed_mps: 10
  n_scans: 60
  scan_every: 1
registration:
  method: perturbed
  loop_radius_m: 0
