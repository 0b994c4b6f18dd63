# The regression variant of the pcr network (the paper's Table 2 comparison; `fact eval`'s --regression): the
# shipped pcr network's body with the regression head (softplus epsilon in metres, MSE), fine-tuned; not yet
# trained (a 2-core build of this data takes over an hour; see docs/TRAINING.md, "The paper's experiments").
#   fact train configs/pcr_regression.yaml, then copy RUN/model.pt to fact/models/pcr_regression.pt
# Data:
#   fact dataset build --out /work/data/pcr_r1 --scenes 3 --seed 31 --perturbed 2 --max-points 40000 --sensors hdl64,hdl32
data: [/work/data/pcr_r1]
out: /work/data/runs/pcr_regression
model: small
head: regression
init_from: pcr
epochs: 6
batch_size: 16
lr: 0.0001
weight_decay: 0.0001
lr_step: 3
lr_gamma: 0.5
seed: 0
threads: 2
augment: true
balance: weights
split_fractions: [0.7, 0.15, 0.15]
split_seed: 0
progress: false
