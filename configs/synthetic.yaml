# The shipped `synthetic` model (model_id e06c64c19f50, 2026-12-24; docs/MODEL_CARD.md): the pcr network's body
# (32adf48d1c5d) with a fresh ten-level output, fine-tuned on the CorAl-style ten-level set (yaw theta and
# planar offset e_d in {(0,0), (0.01 rad, 0.1 m), ..., (0.09, 0.9)}, random sign and direction), then its
# statistics trees:
#   fact train configs/synthetic.yaml
#   fact train-trees configs/synthetic.yaml --model /work/data/runs/synthetic_v2/model.pt --out fact/models/synthetic.pt
# Data:
#   fact dataset build --task synthetic --out /work/data/syn_v2 --scenes 20 --scans 14 --gaps 1,2 --seed 21 --max-points 40000
data: [/work/data/syn_v2]
out: /work/data/runs/synthetic_v2
model: small
head: classification
init_from: pcr
epochs: 8
batch_size: 16
lr: 0.0002
weight_decay: 0.0001
lr_step: 4
lr_gamma: 0.5
seed: 0
threads: 2
augment: true
balance: weights
split_fractions: [0.7, 0.15, 0.15]
split_seed: 0
progress: false
