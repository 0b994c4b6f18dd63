# Houses set back behind fences and trees, gaps between lots: medium difficulty.
name: suburban
seed: 2
sensor: hdl32
world:
  style: suburban
  seed: 2
  length_m: 1000
  params:
    block_m: [70, 110]
drive:
  speed_mps: 8
  n_scans: 200
  scan_every: 8      # 3.2 m apart
registration:
  method: gicp
  loop_radius_m: 8
  loop_min_gap: 30
