# Held-out errors drive with realistic sweeps, deskewed as a mapping pipeline does (by the motion GICP odometry
# estimates; scenes/eval/sweep/ holds the raw ones): the first-draw recipe of scenes/eval/errors/carpark_h.yaml, each firing from
# its own pose along the drive (then deskewed) and moving actors (docs/MODEL_CARD.md, "Realistic sweeps").
name: sweep-deskewed-errors-carpark-h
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
  deskew: true
lidar:
  sweep_motion: true
actors:
  vehicles_per_km: 15
  pedestrians_per_km: 40
