"""The time grid every part shares.

The simulators step at 10 Hz; the predictor sees 2 Hz frames (the past 4, the current one
included, and predicts the next 12, 6 s, as in the paper and AgentFormer's nuScenes setting);
the MPC plans on a 0.2 s grid.
"""

from __future__ import annotations

SIM_DT = 0.1  # s per env.step
FRAME_DT = 0.5  # s between prediction frames (2 Hz)
PAST_FRAMES = 4  # observed frames per agent, oldest first, the last one is "now"
FUTURE_FRAMES = 12  # predicted frames, at t + 0.5 s .. t + 6.0 s
PLAN_DT = 0.2  # s per MPC step
STEPS_PER_FRAME = round(FRAME_DT / SIM_DT)  # sim steps between two prediction frames (5)
