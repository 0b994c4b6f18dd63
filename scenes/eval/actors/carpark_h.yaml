# Held-out errors drive with moving actors and instantaneous sweeps (every ray from the scan's one pose): the
# first-draw recipe of scenes/eval/errors/carpark_h.yaml with the actors of scenes/eval/sweep/, to tell the actors' share of the
# realistic sweeps' loss from the sweep distortion's (docs/MODEL_CARD.md, "Realistic sweeps").
name: actors-errors-carpark-h
seed: 34
sensor: hdl32
world:
  style: carpark
  seed: 34
  length_m: 400
drive:
  speed_mps: 6
  n_scans: 50
  scan_every: 8
registration:
  method: perturbed
  loop_radius_m: 0
actors:
  vehicles_per_km: 15
  pedestrians_per_km: 40
