#!/usr/bin/env bash
# A tiny study: the protocol tiny_study.toml (controlled vs random at K = 3 on cut-ins), stopped after
# BRANCHES event branches (default 6, a few minutes on 2 cores); results.md and the figures go to OUT.
# Rerunning resumes from OUT/branches.jsonl.
set -euo pipefail
cd "$(dirname "$0")/.."
prefcvae study --protocol examples/tiny_study.toml --out "${OUT:-runs/tiny-study}" \
    --max-branches "${BRANCHES:-6}" --workers "${WORKERS:-2}"
