# Second draw of suburban_f.yaml's recipe with a fresh seed (added 2026-12-17, after the 32adf48d1c5d network was chosen):
# scored by `make eval` with the first eight, never used to choose a model.
name: confirm-errors-suburban-f
seed: 232
sensor: hdl64
world:
  style: suburban
  seed: 232
  length_m: 400
drive:
  speed_mps: 10
  n_scans: 50
  scan_every: 3
registration:
  method: perturbed
  loop_radius_m: 0
