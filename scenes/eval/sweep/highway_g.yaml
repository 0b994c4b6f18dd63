# Held-out errors drive with realistic sweeps: the first-draw recipe of scenes/eval/errors/highway_g.yaml, each firing from
# its own pose along the drive (raw sweeps, not deskewed) and moving actors (docs/MODEL_CARD.md, "Realistic sweeps").
name: sweep-errors-highway-g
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
  deskew: false  # raw sweeps, as KITTI's
lidar:
  sweep_motion: true
actors:
  vehicles_per_km: 15
  pedestrians_per_km: 40
