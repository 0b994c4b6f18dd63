# The shipped `pcr` model: the CPU-sized network on the simulated PCR shards (see docs/MODEL_CARD.md).
data: [/work/data/pcr_v1]
out: /work/data/runs/pcr_small
model: small
head: classification
epochs: 30
batch_size: 16
lr: 0.001
weight_decay: 0.0001
lr_step: 12
lr_gamma: 0.5
seed: 0
threads: 2
augment: true
balance: weights
val_scenes: [pcr-1-011-suburban-hdl32, pcr-1-007-highway-hdl64]
test_scenes: [pcr-1-013-carpark-hdl32, pcr-1-004-corridor-hdl32]
train_scenes: [pcr-1-000-urban-hdl32, pcr-1-001-suburban-hdl32, pcr-1-002-highway-hdl32, pcr-1-003-carpark-hdl32,
               pcr-1-005-urban-hdl64, pcr-1-006-suburban-hdl64, pcr-1-008-carpark-hdl64, pcr-1-009-corridor-hdl64,
               pcr-1-010-urban-hdl32, pcr-1-012-highway-hdl32, pcr-1-014-corridor-hdl32, pcr-1-015-urban-hdl64]
