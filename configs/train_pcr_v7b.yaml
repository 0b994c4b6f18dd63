# Session 7, second stage (the shipped pcr): 2 epochs at lr 5e-5 from the result of configs/train_pcr_v7.yaml,
# on the same data without pcr_v8's odometry items (highway slides the features cannot see: they taught a
# prior on the scene, not evidence of misalignment; docs/MODEL_CARD.md). The shipped run read a copy of pcr_v8
# holding only its perturbed rows (pcr_v8p), the same items in the same order as `drop_sources` below.
data: [/work/data/pcr_v5, /work/data/pcr_v6, /work/data/pcr_v7, /work/data/pcr_v8]
drop_sources: {/work/data/pcr_v8: [odometry]}
out: /work/data/runs/pcr_v7b
model: small
head: classification
init_from: /work/data/runs/pcr_v7/model.pt
epochs: 2
batch_size: 16
lr: 0.00005
weight_decay: 0.0001
lr_step: 4
lr_gamma: 0.5
seed: 0
threads: 2
augment: true
balance: weights
val_scenes: [pcr-5-001-urban-hdl64, pcr-5-010-carpark-hdl32]
test_scenes: []
