# The paper's Table 3 (`fact eval`'s --finetuned): the shipped pcr network fine-tuned on HDL-64E registration
# pairs alone (the paper fine-tunes its HDL-32E model on GeoTransformer-registered KITTI pairs and merges I0 and I1
# after prediction; here the pairs are registered by the simulator's GICP and the start is the shipped network,
# which saw HDL-64E scans among others). The same data as configs/pcr_regression.yaml. Then copy RUN/model.pt to
# fact/models/pcr_hdl64.pt.
#   fact train configs/pcr_hdl64.yaml
# Data (three HDL-64E drives: urban, suburban, highway; 594 pairs, 24 min on 2 cores):
#   fact dataset build --out /work/data/pcr_r1 --scenes 3 --seed 31 --perturbed 2 --max-points 40000 --sensors hdl64,hdl32
data: [/work/data/pcr_r1]
out: /work/data/runs/pcr_hdl64
model: small
head: classification
init_from: pcr
epochs: 4
batch_size: 16
lr: 0.00005
weight_decay: 0.0001
lr_step: 2
lr_gamma: 0.5
seed: 0
threads: 1  # trained side by side with configs/pcr_regression.yaml on 2 cores
augment: true
balance: weights
val_scenes: [pcr-31-001-suburban-hdl64]
test_scenes: []
progress: false
