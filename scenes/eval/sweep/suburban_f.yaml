# Held-out errors drive with realistic sweeps: the first-draw recipe of scenes/eval/errors/suburban_f.yaml, each firing from
# its own pose along the drive (raw sweeps, not deskewed) and moving actors (docs/MODEL_CARD.md, "Realistic sweeps").
name: sweep-errors-suburban-f
seed: 32
sensor: hdl64
world:
  style: suburban
  seed: 32
  length_m: 400
drive:
  speed_mps: 10
  n_scans: 50
  scan_every: 3
registration:
  method: perturbed
  loop_radius_m: 0
  deskew: false  # raw sweeps, as KITTI's
lidar:
  sweep_motion: true
actors:
  vehicles_per_km: 15
  pedestrians_per_km: 40
