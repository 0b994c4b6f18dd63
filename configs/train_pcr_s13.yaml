# Session 13 (the shipped pcr weights, docs/MODEL_CARD.md): the session-7 weights fine-tuned on relief Velodyne
# scenes and a simulated OS1-128, distilled from themselves (learning without forgetting).
# Teacher and start, the session-7 weights (model_id 8d2cb257f3a0): git show 0adf2ea:fact/models/pcr.pt > /work/data/pcr_s7.pt
# Data:
#   fact dataset build --out /work/data/pcr_s11 --scenes 4 --seed 11 --perturbed 2 --max-points 40000 \
#       --sensors hdl64,hdl32 --styles facade,carpark
#   fact dataset build --out /work/data/pcr_s12 --scenes 3 --seed 11 --perturbed 2 --max-points 40000 \
#       --sensors os128 --styles facade,carpark
#   fact dataset build --out /work/data/pcr_v11 --scenes 12 --seed 13 --perturbed 4 --max-points 40000 \
#       --sensors hdl64,hdl32 --styles facade,houses,highway,carpark,corridor,mixed
# pcr_v11's HDL-32E half (scenes 6-11) is left out (test_scenes): it was not built when this ran.
data: [/work/data/pcr_s11, /work/data/pcr_s12, /work/data/pcr_v11]
out: /work/data/runs/pcr_s13
model: small
head: classification
init_from: /work/data/pcr_s7.pt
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
val_scenes: [pcr-11-002-facade-hdl32, pcr-11-002-facade-os128]
test_scenes: [pcr-13-006-facade-hdl32, pcr-13-007-houses-hdl32, pcr-13-008-highway-hdl32, pcr-13-009-carpark-hdl32, pcr-13-010-corridor-hdl32, pcr-13-011-mixed-hdl32]
progress: false
distill_from: /work/data/pcr_s7.pt
distill_weight: 0.5
