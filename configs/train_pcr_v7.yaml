# Session 7: fine-tune the shipped `pcr` model (session 6) on its data plus two builds with four perturbed
# estimates per pair (more items in classes I1-I4 per simulated scene). See docs/MODEL_CARD.md. Data:
#   pcr_v5, pcr_v6: as in configs/train_pcr_v5.yaml
#   fact dataset build --out /work/data/pcr_v7 --scenes 10 --seed 7 --perturbed 4 --max-points 40000 \
#       --sensors hdl64,hdl32 --styles urban,suburban,carpark,mixed
#   fact dataset build --out /work/data/pcr_v8 --scenes 2 --seed 8 --perturbed 4 --max-points 40000 \
#       --sensors hdl64,hdl32 --styles highway
# Validation: the session-6 scenes, so that the two models compare on the same items.
data: [/work/data/pcr_v5, /work/data/pcr_v6, /work/data/pcr_v7, /work/data/pcr_v8]
out: /work/data/runs/pcr_v7
model: small
head: classification
init_from: pcr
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
