# The shipped pcr model's statistics trees (model_id a51161222899, 2026-12-17; docs/MODEL_CARD.md):
#   fact train-trees configs/pcr_trees.yaml --model pcr --out fact/models/pcr.pt
# (--model pcr takes the shipped network alone; its trees are replaced.) The network is the one of
# configs/pcr_network.yaml, kept as it is; the trees learn from the same shard folders (built as listed
# there), all of pcr_v11 included, and their weight is chosen on the same validation scenes. `out` is unused
# by train-trees (a training config needs one).
data: [/work/data/pcr_s11, /work/data/pcr_s12, /work/data/pcr_v11]
out: /work/data/runs/pcr_trees
seed: 0
balance: weights
val_scenes: [pcr-11-002-facade-hdl32, pcr-11-002-facade-os128]
