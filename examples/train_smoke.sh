#!/usr/bin/env bash
# A one-minute training smoke run: the CPU-size model (predictor/configs/small.yaml) for one epoch on the
# first WINDOWS (default 300) training windows of the nuScenes trajectories, then its evaluation report.
# PREFCVAE_DATA: the data root (label/<split>/, map_0.1/); default ../shared/data/nuscenes_pred.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA="${PREFCVAE_DATA:-../shared/data/nuscenes_pred}"
OUT="${OUT:-runs/train-smoke}"
rm -rf "$OUT"  # a fresh run folder each time (prefcvae train refuses to overwrite one)
prefcvae train --data "$DATA" --out "$OUT" --preset small --epochs 1 --max-windows "${WINDOWS:-300}" \
    --val-windows 64 --threads 1
CKPT="$(ls "$OUT"/ckpt/*.pt | tail -n 1)"
prefcvae evaluate --checkpoint "$CKPT" --data "$DATA" --max-windows 64 --out "$OUT/report.json" --quiet
python3 -c "import json, sys; r = json.load(open(sys.argv[1])); print({k: r[k] for k in ('minADE_5', 'minFDE_5', 'monotonic', 'n_windows')})" "$OUT/report.json"
