# Session 8, tried and NOT shipped (held-out figures no better; docs/MODEL_CARD.md, "Tried in session 8"):
# fine-tune the shipped `pcr` model (session 7) on its data plus a build at KITTI's own spacing
# (every 10 Hz scan, ~0.6-1.4 m apart).
# Data: pcr_v5-v8 as in configs/train_pcr_v7.yaml, and
#   fact dataset build --out /work/data/pcr_v9 --scenes 8 --seed 9 --perturbed 4 --max-points 40000 \
#       --sensors hdl64,hdl32 --styles urban,suburban,carpark,mixed --spacing 0.6,1.4
# pcr_v8's odometry items stay out (highway slides the features cannot see; configs/train_pcr_v7b.yaml).
# Validation: the session-6 scenes and one dense-spacing scene.
data: [/work/data/pcr_v5, /work/data/pcr_v6, /work/data/pcr_v7, /work/data/pcr_v8, /work/data/pcr_v9]
drop_sources: {/work/data/pcr_v8: [odometry]}
out: /work/data/runs/pcr_v9
model: small
head: classification
init_from: pcr
epochs: 4
batch_size: 16
lr: 0.0001
weight_decay: 0.0001
lr_step: 2
lr_gamma: 0.5
seed: 0
threads: 2
augment: true
balance: weights
val_scenes: [pcr-5-001-urban-hdl64, pcr-5-010-carpark-hdl32, pcr-9-003-mixed-hdl64]
test_scenes: []
