#!/usr/bin/env bash
# Your own agent (my_agent.py, in this folder) against two built-in modes on the same seeds.
# Run from anywhere; EPISODES and DURATION (s) size the run (default 4 episodes of 10 s, ~1 min).
# --agent imports my_agent from the current folder, so the command runs here, in examples/.
set -euo pipefail
cd "$(dirname "$0")"
prefcvae bench --agent my_agent:make --modes controlled,cv --scenarios cut-in \
    --episodes "${EPISODES:-4}" --duration "${DURATION:-10}" --out "${OUT:-../runs/my-agent}"
