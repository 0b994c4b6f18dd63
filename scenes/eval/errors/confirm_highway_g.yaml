# Second draw of highway_g.yaml's recipe with a fresh seed (added 2026-12-17, after the 32adf48d1c5d network was chosen):
# scored by `make eval` with the first eight, never used to choose a model.
name: confirm-errors-highway-g
seed: 233
sensor: hdl64
world:
  style: highway
  seed: 233
  length_m: 500
drive:
  speed_mps: 20
  n_scans: 50
  scan_every: 2
registration:
  method: perturbed
  loop_radius_m: 0
