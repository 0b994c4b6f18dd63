# A fine-tune on realistic sweeps with the moving-object rule in the features (fact.features.moving), tried and
# not shipped (9ffa7aecdb0a with the shipped trees and temperature 0.619: the rule's figures on the simulated sets, worse on the real
# HDL-32E pair; docs/MODEL_CARD.md, "Realistic sweeps"): the
# a51161222899 model's network (32adf48d1c5d) as start and teacher, learning without forgetting, on HDL-64E and
# HDL-32E scenes of instantaneous, raw or deskewed sweeps with moving vehicles and pedestrians (pcr_r40's recipe,
# built with --drop-moving), beside three static scenes (pcr_r1's, the same):
#   git show ada8305:fact/models/pcr.pt > /work/data/pcr_a51161222899.pt
#   fact dataset build --out /work/data/pcr_r40m --scenes 16 --seed 40 --perturbed 2 --max-points 40000 \
#       --sensors hdl64,hdl32 --styles urban,highway,suburban,carpark --sweep-realism --drop-moving
#   fact dataset build --out /work/data/pcr_r1m --scenes 3 --seed 31 --perturbed 2 --max-points 40000 \
#       --sensors hdl64,hdl32 --drop-moving
# (pcr_r40m's scenes are read as far as they are built; this run stopped it after scene 6: HDL-64E 0-3, HDL-32E
# 4-6.) With the actors out of the features what is left to learn is the sweeps' distortion, so the recipe is the
# first realistic-sweep fine-tune's (distillation 0.5, learning rate 5e-5). Best epoch: the first. Then the shipped statistics trees are pooled with it (fact.learn.weights.write_with,
# trees and trees_trained_on from the a51161222899 file).
data: [/work/data/pcr_r40m, /work/data/pcr_r1m]
out: /work/data/runs/pcr_sweep_moving
model: small
head: classification
init_from: /work/data/pcr_a51161222899.pt
distill_from: /work/data/pcr_a51161222899.pt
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
val_scenes: [pcr-40-002-suburban-hdl64, pcr-40-006-suburban-hdl32, pcr-31-001-suburban-hdl64]
progress: false
