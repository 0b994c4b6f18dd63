# Held-out errors drive with moving actors and instantaneous sweeps (every ray from the scan's one pose): the
# first-draw recipe of scenes/eval/errors/highway_g.yaml with the actors of scenes/eval/sweep/, to tell the actors' share of the
# realistic sweeps' loss from the sweep distortion's (docs/MODEL_CARD.md, "Realistic sweeps").
name: actors-errors-highway-g
seed: 33
sensor: hdl64
world:
  style: highway
  seed: 33
  length_m: 500
drive:
  speed_mps: 20
  n_scans: 50
  scan_every: 2
registration:
  method: perturbed
  loop_radius_m: 0
actors:
  vehicles_per_km: 15
  pedestrians_per_km: 40
