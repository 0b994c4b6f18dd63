# The shipped `pcr` model: the CPU-sized network on the simulated PCR shards (see docs/MODEL_CARD.md).
data: [/work/data/pcr_v1]
out: /work/data/runs/pcr_small
model: small
head: classification
epochs: 40
batch_size: 16
lr: 0.001
weight_decay: 0.0001
lr_step: 15
lr_gamma: 0.5
seed: 0
threads: 2
augment: true
balance: weights
split_fractions: [0.7, 0.15, 0.15]
