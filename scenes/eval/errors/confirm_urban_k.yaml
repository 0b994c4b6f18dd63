# Second draw of urban_k.yaml's recipe with a fresh seed (added 2026-12-17, after the 32adf48d1c5d network was chosen):
# scored by `make eval` with the first eight, never used to choose a model.
name: confirm-errors-urban-k
seed: 235
sensor: hdl64
world:
  style: urban
  seed: 235
  length_m: 300
drive:
  speed_mps: 9
  n_scans: 60
  scan_every: 1
registration:
  method: perturbed
  loop_radius_m: 0
