# Second stage of the 8d2cb257f3a0 weights (2026-12-16), the start and teacher of the shipped network
# (configs/pcr_network.yaml): 2 epochs at lr 5e-5 from the result of configs/pcr_start.yaml, on the same data
# without pcr_v8's odometry items (highway slides the features cannot see: they taught a prior on the scene,
# not evidence of misalignment; docs/EXPERIMENTS.md, 2026-12-16). The original run read a copy of pcr_v8
# holding only its perturbed rows (pcr_v8p), the same items in the same order as `drop_sources` below.
data: [/work/data/pcr_v5, /work/data/pcr_v6, /work/data/pcr_v7, /work/data/pcr_v8]
drop_sources: {/work/data/pcr_v8: [odometry]}
out: /work/data/runs/pcr_start_no_slides
model: small
head: classification
init_from: /work/data/runs/pcr_start/model.pt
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
