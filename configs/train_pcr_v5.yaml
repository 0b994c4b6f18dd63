# Sessions 5-6: fine-tune the shipped `pcr` model on a fresh build with the HDL-64E's two laser blocks and
# features over at most 40k points per cloud (fact.pair.align_pair). See docs/MODEL_CARD.md. Data:
#   fact dataset build --out /work/data/pcr_v5 --scenes 12 --seed 5 --perturbed 2 --max-points 40000 \
#       --sensors hdl64,hdl32 --styles highway,urban,corridor,suburban,carpark,mixed
#   fact dataset build --out /work/data/pcr_v6 --scenes 4 --seed 6 --perturbed 2 --max-points 40000 \
#       --sensors hdl64,hdl32 --styles urban,suburban,carpark
# Validation (chosen before training, session 6): an HDL-64E urban and an HDL-32E car park scene, the kinds
# of scene the held-out sets and KITTI hold (a corridor or a highway would select on unobservable slides).
data: [/work/data/pcr_v5, /work/data/pcr_v6]
out: /work/data/runs/pcr_v5
model: small
head: classification
init_from: pcr
epochs: 8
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
