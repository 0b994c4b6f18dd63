# The shipped network fine-tuned on realistic sweeps (docs/MODEL_CARD.md): the 32adf48d1c5d network (shipped
# 2026-12-17, commit 04ddaa1) as start and teacher, learning without forgetting, on eight HDL-64E and HDL-32E
# scenes: three of instantaneous sweeps, three of raw sweeps (each firing from its own pose along the drive)
# and two deskewed by the estimated motion, all with moving vehicles and pedestrians:
#   git show 04ddaa1:fact/models/pcr.pt > /work/data/pcr_32adf48d1c5d.pt
#   fact dataset build --out /work/data/pcr_r18 --scenes 8 --seed 18 --perturbed 2 --max-points 40000 \
#       --sensors hdl64,hdl32 --styles urban,highway,suburban,carpark --sweep-realism
# Then the statistics trees of the shipped model are pooled with it as before (fact.learn.trees) and the
# temperature chosen on scenes/val (fact calibrate).
data: [/work/data/pcr_r18]
out: /work/data/runs/pcr_sweep
model: small
head: classification
init_from: /work/data/pcr_32adf48d1c5d.pt
distill_from: /work/data/pcr_32adf48d1c5d.pt
distill_weight: 0.5
epochs: 3
batch_size: 16
lr: 0.00005
weight_decay: 0.0001
lr_step: 2
lr_gamma: 0.5
seed: 0
threads: 2
augment: true
balance: weights
val_scenes: [pcr-18-002-suburban-hdl64]
progress: false
