# Session 15 (the shipped pcr weights' statistics trees, docs/MODEL_CARD.md):
#   fact train-trees configs/trees_pcr_s15.yaml --model pcr --out fact/models/pcr.pt
# The network is the session-13 one (configs/train_pcr_s13.yaml), kept as it is; the trees learn from the same
# shard folders (built as listed there), all of pcr_v11 included, and their weight is chosen on the same
# validation scenes. `out` is unused by train-trees (a training config needs one).
data: [/work/data/pcr_s11, /work/data/pcr_s12, /work/data/pcr_v11]
out: /work/data/runs/trees_s15
seed: 0
balance: weights
val_scenes: [pcr-11-002-facade-hdl32, pcr-11-002-facade-os128]
