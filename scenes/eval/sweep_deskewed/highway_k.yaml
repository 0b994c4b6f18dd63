# Held-out errors drive with realistic sweeps, deskewed as a mapping pipeline does (by the motion GICP odometry
# estimates; scenes/eval/sweep/ holds the raw ones): the first-draw recipe of scenes/eval/errors/highway_k.yaml, each firing from
# its own pose along the drive (then deskewed) and moving actors (docs/MODEL_CARD.md, "Realistic sweeps").
name: sweep-deskewed-errors-highway-k
seed: 38
sensor: hdl64
world:
  style: highway
  seed: 38
  length_m: 400
drive:
  speed_mps: 20
  n_scans: 60
  scan_every: 1
registration:
  method: perturbed
  loop_radius_m: 0
  deskew: true
lidar:
  sweep_motion: true
actors:
  vehicles_per_km: 15
  pedestrians_per_km: 40
