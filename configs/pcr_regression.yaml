# The regression variant of the pcr network (the paper's Table 2 comparison; `fact eval`'s --regression): the
# shipped pcr network's body with the regression head (softplus epsilon in metres; MSE on epsilon capped at 1 m,
# fact.learn.losses), fine-tuned on three HDL-64E registration drives (urban, suburban, highway: the build's
# sensors cycle per six scenes, so all three are HDL-64E). Then copy RUN/model.pt to fact/models/pcr_regression.pt.
#   fact train configs/pcr_regression.yaml
# Data (594 pairs, 24 min on 2 cores):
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
threads: 1  # trained side by side with configs/pcr_hdl64.yaml on 2 cores
augment: true
balance: weights
val_scenes: [pcr-31-001-suburban-hdl64]
test_scenes: []
progress: false
