# The shipped `pcr` model (session 2): the CPU-sized network on the v2 PCR shards (odometry-registered and
# perturbed pairs, slides along the travel direction, class I4 up to 10 m), started from the session-1
# weights. See docs/MODEL_CARD.md. Build the data first:
#   fact dataset build --out /work/data/pcr_v2 --scenes 60 --seed 1     (resumable; stopped early here)
data: [/work/data/pcr_v2]
out: /work/data/runs/pcr_v2
model: small
head: classification
init_from: pcr
epochs: 12
batch_size: 16
lr: 0.0005
weight_decay: 0.0001
lr_step: 5
lr_gamma: 0.5
seed: 0
threads: 2
augment: true
balance: weights
val_scenes: [pcr-1-003-carpark-hdl32]
test_scenes: []
