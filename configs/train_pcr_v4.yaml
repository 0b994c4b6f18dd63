# The shipped `pcr` model (session 4): the CPU-sized network on the v2 + v3 + v4 PCR shards, started from
# the session-3 weights. See docs/MODEL_CARD.md. Build the data first (all resumable; stopped early here):
#   fact dataset build --out /work/data/pcr_v2 --scenes 60 --seed 1
#   fact dataset build --out /work/data/pcr_v3 --scenes 24 --seed 2 --perturbed 2
#   fact dataset build --out /work/data/pcr_v4 --scenes 24 --seed 3 --perturbed 2 --sensors hdl64 \
#       --styles highway,corridor,mixed,suburban,urban,carpark
data: [/work/data/pcr_v2, /work/data/pcr_v3, /work/data/pcr_v4]
out: /work/data/runs/pcr_v4
model: small
head: classification
init_from: pcr
epochs: 16
batch_size: 16
lr: 0.0003
weight_decay: 0.0001
lr_step: 5
lr_gamma: 0.5
seed: 0
threads: 2
augment: true
balance: weights
val_scenes: [pcr-1-003-carpark-hdl32, pcr-2-007-suburban-hdl64]
test_scenes: []
