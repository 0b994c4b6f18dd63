# The shipped pcr network (model_id 32adf48d1c5d, 2026-12-17; docs/MODEL_CARD.md): the 8d2cb257f3a0 weights
# fine-tuned on relief Velodyne scenes and a simulated OS1-128, distilled from themselves (learning without
# forgetting). Its statistics trees: configs/pcr_trees.yaml.
#   fact train configs/pcr_network.yaml
# Start and teacher, the 8d2cb257f3a0 weights (shipped 2026-12-16; configs/pcr_start.yaml and
# configs/pcr_start_no_slides.yaml trained them), taken from git:
#   git show a7a345b:fact/models/pcr.pt > /work/data/pcr_8d2cb257f3a0.pt
# Data:
#   fact dataset build --out /work/data/pcr_s11 --scenes 4 --seed 11 --perturbed 2 --max-points 40000 \
#       --sensors hdl64,hdl32 --styles facade,carpark
#   fact dataset build --out /work/data/pcr_s12 --scenes 3 --seed 11 --perturbed 2 --max-points 40000 \
#       --sensors os128 --styles facade,carpark
#   fact dataset build --out /work/data/pcr_v11 --scenes 12 --seed 13 --perturbed 4 --max-points 40000 \
#       --sensors hdl64,hdl32 --styles facade,houses,highway,carpark,corridor,mixed
# pcr_v11's HDL-32E half (scenes 6-11) is left out (test_scenes): it was not built yet when this network was
# trained. The trees (configs/pcr_trees.yaml) do use it.
data: [/work/data/pcr_s11, /work/data/pcr_s12, /work/data/pcr_v11]
out: /work/data/runs/pcr_network
model: small
head: classification
init_from: /work/data/pcr_8d2cb257f3a0.pt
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
distill_from: /work/data/pcr_8d2cb257f3a0.pt
distill_weight: 0.5
