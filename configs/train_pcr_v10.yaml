# Session 9, tried and NOT shipped (docs/MODEL_CARD.md, "Tried in session 9"): fine-tune the shipped
# `pcr` model (session 7) on its data plus a build with varied lidar
# noise and narrow streets, for scans less like the simulator's own (the real HDL-32E pair,
# docs/MODEL_CARD.md "Real scans").
# Data: pcr_v5-v8 as in configs/train_pcr_v7.yaml, pcr_v9 as in configs/train_pcr_v9.yaml, and
#   fact dataset build --out /work/data/pcr_v10 --scenes 8 --seed 10 --perturbed 4 --max-points 40000 \
#       --sensors hdl64,hdl32 --styles alley,urban,suburban,mixed --spacing 0.6,4.5 --lidar-variation
# pcr_v8's odometry items stay out (highway slides the features cannot see; configs/train_pcr_v7b.yaml).
# Validation: the session-6 scenes, one dense-spacing scene and one noisy HDL-32E alley.
data: [/work/data/pcr_v5, /work/data/pcr_v6, /work/data/pcr_v7, /work/data/pcr_v8, /work/data/pcr_v9, /work/data/pcr_v10]
drop_sources: {/work/data/pcr_v8: [odometry]}
out: /work/data/runs/pcr_v10
model: small
head: classification
init_from: pcr
epochs: 2
batch_size: 16
lr: 0.00005
weight_decay: 0.0001
lr_step: 1
lr_gamma: 0.5
seed: 0
threads: 2
augment: true
balance: weights
val_scenes: [pcr-5-001-urban-hdl64, pcr-5-010-carpark-hdl32, pcr-9-003-mixed-hdl64, pcr-10-004-alley-hdl32]
test_scenes: []
