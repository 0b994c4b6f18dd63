#!/usr/bin/env bash
# The adaptation test (docs/MODEL_CARD.md, "Adaptation"): a model trained on two sensors (the Velodyne
# HDL-64E and HDL-32E: the 8d2cb257f3a0 weights, from git history) adapted by `fact adapt` to a simulated
# Ouster OS1-128 scene with no ground truth, against the same model fine-tuned on OS1-128 scenes with
# ground truth (learning without forgetting, as the shipped network was); all three scored on three
# OS1-128 drives with errors of every class (scenes/adapt/errors_*.yaml).
# Resumable: every step keeps its output in WORK and a rerun skips what is done. ~1.5 h on 2 cores.
# Usage: scripts/eval_adapt.sh [WORK] [CACHE]; the summary goes to reports/adapt/summary.json.
set -euo pipefail
WORK=${1:-${FACT_CACHE:-$HOME/.cache/fact}/adapt}
CACHE=${2:-${FACT_CACHE:-$HOME/.cache/fact}}
BIN=${BIN:-.venv/bin}
mkdir -p "$WORK" reports/adapt
START=$WORK/pcr_8d2cb257f3a0.pt
[ -s "$START" ] || git show a7a345b:fact/models/pcr.pt > "$START" \
  || { echo "needs the git history (commit a7a345b holds the two-sensor weights)"; exit 2; }

# The supervised reference: OS1-128 scenes with ground truth, the start fine-tuned on three, validated on one.
$BIN/fact dataset build --out "$WORK/os128_gt" --scenes 4 --seed 43 --perturbed 2 --max-points 40000 \
  --sensors os128 --styles urban,suburban,carpark,mixed
cat > "$WORK/gt.yaml" <<YAML
data: [$WORK/os128_gt]
out: $WORK/run_gt
model: small
init_from: $START
distill_from: $START
distill_weight: 0.5
epochs: 3
lr: 0.00005
lr_step: 2
lr_gamma: 0.5
threads: 2
balance: weights
val_scenes: [pcr-43-003-mixed-os128]
progress: false
YAML
[ -s "$WORK/run_gt/model.pt" ] || $BIN/fact train "$WORK/gt.yaml" $([ -e "$WORK/run_gt/last.pt" ] && echo --resume)

# The user's scene, registered by GICP; no ground truth is read by fact adapt.
USER_SCENE=$($BIN/fact simulate scenes/adapt/user_os128.yaml --cache "$CACHE" | tail -n 1)
[ -s "$WORK/adapted.pt" ] || $BIN/fact adapt "$USER_SCENE" --model "$START" --out "$WORK/adapted.pt"

SCORED=$(for r in scenes/adapt/errors_os128_*.yaml; do $BIN/fact simulate "$r" --cache "$CACHE" | tail -n 1; done)
for m in start:$START adapted:$WORK/adapted.pt gt:$WORK/run_gt/model.pt; do
  $BIN/fact eval $SCORED --model "${m#*:}" --out "$WORK/eval_${m%%:*}" --features "$WORK/features"
done
$BIN/python - "$WORK" <<'PY'
import json, sys
from pathlib import Path
import torch
work = Path(sys.argv[1])
rows = {}
for name in ("start", "adapted", "gt"):
    m = json.loads((work / f"eval_{name}" / "report.json").read_text())["all"]
    rows[name] = {k: m[k] for k in ("n", "accuracy", "within_one", "recall_at_precision_0.9", "ece")}
adaptation = torch.load(work / "adapted.pt", map_location="cpu", weights_only=True)["adaptation"]
doc = {"scored": rows, "adaptation": {k: adaptation[k] for k in ("chosen", "checked", "n_qualified", "n_edges", "refused")}}
Path("reports/adapt/summary.json").write_text(json.dumps(doc, indent=1))
for name, r in rows.items():
    print(f"{name:8s} {r['n']} edges: exact {r['accuracy']:.3f}, within one {r['within_one']:.3f}, "
          f"recall at precision 0.9 {r['recall_at_precision_0.9']:.3f}, ECE {r['ece']:.3f}")
print("chosen:", adaptation["chosen"])
PY
