# Held-out errors drive with realistic sweeps: the first-draw recipe of scenes/eval/errors/urban_e.yaml, each firing from
# its own pose along the drive (raw sweeps, not deskewed) and moving actors (docs/MODEL_CARD.md, "Realistic sweeps").
name: sweep-errors-urban-e
seed: 31
sensor: hdl64
world:
  style: urban
  seed: 31
  length_m: 400
drive:
  speed_mps: 8
  n_scans: 60
  scan_every: 3
registration:
  method: perturbed
  loop_radius_m: 8
  loop_min_gap: 30
  deskew: false  # raw sweeps, as KITTI's
lidar:
  sweep_motion: true
actors:
  vehicles_per_km: 15
  pedestrians_per_km: 40
