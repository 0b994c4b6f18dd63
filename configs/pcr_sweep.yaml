# A fine-tune on realistic sweeps, tried and not shipped (26edf1f0e86d with the shipped trees; it loses a point on
# every held-out set: docs/MODEL_CARD.md, "Realistic sweeps"): the a51161222899
# model's network (32adf48d1c5d) as start and teacher, learning without forgetting, on ten HDL-64E and HDL-32E
# scenes of instantaneous, raw or deskewed sweeps (drawn per scene: 4, 5 and 1 of the ten), all with moving
# vehicles and pedestrians (0-30 and 0-80 per km, drawn per scene),
# beside three HDL-64E scenes without either (so that the static scenes are not forgotten):
#   git show ada8305:fact/models/pcr.pt > /work/data/pcr_a51161222899.pt
#   fact dataset build --out /work/data/pcr_r40 --scenes 16 --seed 40 --perturbed 2 --max-points 40000 \
#       --sensors hdl64,hdl32 --styles urban,highway,suburban,carpark --sweep-realism
#   fact dataset build --out /work/data/pcr_r1 --scenes 3 --seed 31 --perturbed 2 --max-points 40000 --sensors hdl64,hdl32
# (pcr_r40's scenes are read as far as they are built; this run stopped it after scene 9: HDL-64E 0-3, 8-9 and
# HDL-32E 4-7.) The teacher's calls on pairs with actors are the ones to unlearn, so its weight is lower
# than the other fine-tunes' 0.5. Its best epoch is the second. Then the shipped statistics trees are pooled
# with it: fact.learn.weights.write_with(RUN/model.pt, OUT, trees=..., trees_trained_on=...), both entries
# taken from the a51161222899 file.
data: [/work/data/pcr_r40, /work/data/pcr_r1]
out: /work/data/runs/pcr_sweep
model: small
head: classification
init_from: /work/data/pcr_a51161222899.pt
distill_from: /work/data/pcr_a51161222899.pt
distill_weight: 0.3
epochs: 3
batch_size: 16
lr: 0.0001
weight_decay: 0.0001
lr_step: 2
lr_gamma: 0.5
seed: 0
threads: 2
augment: true
balance: weights
val_scenes: [pcr-40-002-suburban-hdl64, pcr-40-006-suburban-hdl32, pcr-31-001-suburban-hdl64]
progress: false
