#!/usr/bin/env bash
# The learning benchmark of the three models on one GPU, as one command that fits one device call:
# the runs go side by side (they share the card and the machine's cores), each with MINUTES of
# training (scene and zoom networks together), fp16 mixed precision (the recipes' optim.amp on
# CUDA) and larger batches; then one table of the results.
#
#   bash benchmarks/gpu_learning.sh [MINUTES] [OUT]          # defaults: 8, $OUT or /tmp/pifhands-gpu
#   DEVICE=cpu VAL=4 TRAIN=40 bash benchmarks/gpu_learning.sh 0.2 /tmp/x   # a dry run of the script here
#
# Each run writes OUT/<model>-<preset>.json (the learning benchmark's JSON) and .err (its log).
# MINUTES is training time only: each run also renders its world once (300 bench images took 31 s
# with three runs on 2 CPU cores) and scores 200 val images twice, scene network alone and with
# the zoom stage (252 s for hand-body-nzl on one CPU thread, the decoder's share of it on the CPU
# with any device). Where one device call may last 10 minutes, pass 5 or 6, not 8.
set -euo pipefail
cd "$(dirname "$0")/.."
MINUTES=${1:-8}
OUT=${2:-${OUT:-/tmp/pifhands-gpu}}
DEVICE=${DEVICE:-cuda}
VAL=${VAL:-200}
THREADS=${THREADS:-4}
mkdir -p "$OUT"
extra=()
if [ -n "${TRAIN:-}" ]; then extra+=(--train-images "$TRAIN"); fi

run() {
    local model=$1 preset=$2
    shift 2
    python benchmarks/learning.py --model "$model" --preset "$preset" --minutes "$MINUTES" --device "$DEVICE" \
        --val-images "$VAL" --curve-images "$VAL" --json --out "$OUT/run-$model-$preset" "${extra[@]}" \
        --set "train.threads=$THREADS" "$@" > "$OUT/$model-$preset.json" 2> "$OUT/$model-$preset.err"
}

run hand sign --set train.batch_size=64 --set hand_zoom.batch_size=256 &
run hand-body-nzl bench --set train.batch_size=64 --set hand_zoom.batch_size=256 &
run body-mpii bench --set train.batch_size=32 &
status=0
for job in $(jobs -p); do wait "$job" || status=1; done

python - "$OUT" <<'EOF'
import json, sys
from pathlib import Path

print(f"{'run':26s} {'scene steps':>11s} {'zoom steps':>10s} {'AP':>8s} {'AP by part':40s} {'hand PCK@0.2':>12s}")
for f in sorted(Path(sys.argv[1]).glob("*-*.json")):
    try:
        r = json.loads(f.read_text())
    except ValueError:
        print(f"{f.stem:26s} failed: see {f.with_suffix('.err')}")
        continue
    parts = ", ".join(f"{k} {v:.4f}" for k, v in r.get("AP_by_part", {}).items())
    zoom = (r.get("hand_zoom") or {}).get("steps", "-")
    pck = r.get("PCK0.2")
    print(f"{f.stem:26s} {r['steps']:>11} {zoom:>10} {r['AP']:>8.4f} {parts:40s} {'-' if pck is None else f'{pck:.3f}':>12s}")
EOF
exit $status
