# Held-out errors drive with moving actors and instantaneous sweeps (every ray from the scan's one pose): the
# first-draw recipe of scenes/eval/errors/urban_k.yaml with the actors of scenes/eval/sweep/, to tell the actors' share of the
# realistic sweeps' loss from the sweep distortion's (docs/MODEL_CARD.md, "Realistic sweeps").
name: actors-errors-urban-k
seed: 35
sensor: hdl64
world:
  style: urban
  seed: 35
  length_m: 300
drive:
  speed_mps: 9
  n_scans: 60
  scan_every: 1
registration:
  method: perturbed
  loop_radius_m: 0
actors:
  vehicles_per_km: 15
  pedestrians_per_km: 40
