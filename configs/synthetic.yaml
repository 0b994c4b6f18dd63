# The shipped `synthetic` model (model_id c9a0772c9eff, 2026-12-15; docs/MODEL_CARD.md): the CPU-sized network
# on the CorAl-style ten-level set (yaw theta and planar offset e_d in {(0,0), (0.01 rad, 0.1 m), ...,
# (0.09, 0.9)}, random sign and direction), from scratch.
#   fact train configs/synthetic.yaml
# Data:
#   fact dataset build --task synthetic --out /work/data/syn_v1 --scenes 12 --scans 14 --gaps 1,2 --seed 7
data: [/work/data/syn_v1]
out: /work/data/runs/synthetic
model: small
head: classification
epochs: 25
batch_size: 16
lr: 0.001
weight_decay: 0.0001
lr_step: 10
lr_gamma: 0.5
seed: 0
threads: 1
augment: true
balance: weights
split_fractions: [0.66, 0.17, 0.17]
split_seed: 0
