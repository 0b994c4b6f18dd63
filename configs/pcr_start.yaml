# First of the two stages that trained the 8d2cb257f3a0 weights (2026-12-16), the start and teacher of the
# shipped network (configs/pcr_network.yaml); the second stage is configs/pcr_start_no_slides.yaml.
# docs/EXPERIMENTS.md, 2026-12-16. From the c7912cb5ba19 weights (shipped 2026-12-16), taken from git:
#   git show 6fd0a1c:fact/models/pcr.pt > /work/data/pcr_c7912cb5ba19.pt
# Data (HDL-64E with KITTI's two laser blocks, features over at most 40k points per cloud):
#   fact dataset build --out /work/data/pcr_v5 --scenes 12 --seed 5 --perturbed 2 --max-points 40000 \
#       --sensors hdl64,hdl32 --styles highway,urban,corridor,suburban,carpark,mixed
#   fact dataset build --out /work/data/pcr_v6 --scenes 4 --seed 6 --perturbed 2 --max-points 40000 \
#       --sensors hdl64,hdl32 --styles urban,suburban,carpark
#   fact dataset build --out /work/data/pcr_v7 --scenes 10 --seed 7 --perturbed 4 --max-points 40000 \
#       --sensors hdl64,hdl32 --styles urban,suburban,carpark,mixed
#   fact dataset build --out /work/data/pcr_v8 --scenes 2 --seed 8 --perturbed 4 --max-points 40000 \
#       --sensors hdl64,hdl32 --styles highway
# Validation: an HDL-64E urban and an HDL-32E car park scene, chosen before the c7912cb5ba19 weights were
# trained, the kinds of scene the held-out sets and KITTI hold (a corridor or a highway would select on
# unobservable slides); the same scenes let the two models compare on the same items.
data: [/work/data/pcr_v5, /work/data/pcr_v6, /work/data/pcr_v7, /work/data/pcr_v8]
out: /work/data/runs/pcr_start
model: small
head: classification
init_from: /work/data/pcr_c7912cb5ba19.pt
epochs: 7
batch_size: 16
lr: 0.0001
weight_decay: 0.0001
lr_step: 4
lr_gamma: 0.5
seed: 0
threads: 2
augment: true
balance: weights
val_scenes: [pcr-5-001-urban-hdl64, pcr-5-010-carpark-hdl32]
test_scenes: []
