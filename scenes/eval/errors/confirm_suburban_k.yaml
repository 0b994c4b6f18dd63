# Second draw of suburban_k.yaml's recipe with a fresh seed (added 2026-12-17, after the 32adf48d1c5d network was chosen):
# scored by `make eval` with the first eight, never used to choose a model.
name: confirm-errors-suburban-k
seed: 236
sensor: hdl64
world:
  style: suburban
  seed: 236
  length_m: 300
drive:
  speed_mps: 12
  n_scans: 60
  scan_every: 1
registration:
  method: perturbed
  loop_radius_m: 0
