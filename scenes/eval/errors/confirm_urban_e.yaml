# Second draw of urban_e.yaml's recipe with a fresh seed (added 2026-12-17, after the 32adf48d1c5d network was chosen):
# scored by `make eval` with the first eight, never used to choose a model.
name: confirm-errors-urban-e
seed: 231
sensor: hdl64
world:
  style: urban
  seed: 231
  length_m: 400
drive:
  speed_mps: 8
  n_scans: 60
  scan_every: 3
registration:
  method: perturbed
  loop_radius_m: 8
  loop_min_gap: 30
