# Held-out errors-of-every-class drive (KITTI-like: HDL-64E city, ~2.5 m between scans): no registration;
# each edge is the ground truth with an error of a uniformly drawn class about a random axis and direction.
name: eval-errors-urban-e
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
