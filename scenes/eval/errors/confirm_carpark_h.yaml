# Second draw of carpark_h.yaml's recipe with a fresh seed (added 2026-12-17, after the 32adf48d1c5d network was chosen):
# scored by `make eval` with the first eight, never used to choose a model.
name: confirm-errors-carpark-h
seed: 234
sensor: hdl32
world:
  style: carpark
  seed: 234
  length_m: 400
drive:
  speed_mps: 6
  n_scans: 50
  scan_every: 8
registration:
  method: perturbed
  loop_radius_m: 0
