"""The batch contract between the data layer and every model.

A batch is a plain ``dict`` of tensors built by ``predictor.data.collate_windows``
from several prediction windows (B windows, padded to N agents). All positions are
in the **world frame** (metres); models normalise internally, so that training and
inference (``predictor.api.Predictor``) see the same inputs.

=============  ========  ====================  =============================================
key            dtype     shape                 meaning
=============  ========  ====================  =============================================
past           float32   [B, N, 4, 2]          positions t-3..t, oldest first (index 3 = now)
past_mask      bool      [B, N, 4]             agent observed at that past frame
fut            float32   [B, N, 12, 2]         positions t+1..t+12 (0 where missing)
fut_mask       bool      [B, N, 12]            agent observed at that future frame
heading        float32   [B, N, 4]             yaw over the past, rad, CCW from +x
vel            float32   [B, N, 4, 2]          velocity over the past, m/s
size           float32   [B, N, 2]             (length, width), m
category       int64     [B, N]                index into ``CATEGORIES``
challenge      bool      [B, N]                prediction-challenge flag at the current frame
agent_mask     bool      [B, N]                a real agent (False = padding)
agent_id       int64     [B, N]                agent index within its scene (-1 = padding)
map            float32   [B, N, 3, P, P]       agent-centred, heading-aligned map patch in [0,1]
                                               (channels: drivable, road divider, lane divider);
                                               all zeros when the scene has no map
has_map        bool      [B]                   the window's scene has a map raster
frame          int64     [B]                   current frame index of the window
scene          list[str] B                     scene name, e.g. ``scene-0103``
=============  ========  ====================  =============================================

An agent is *evaluated* (minADE/FDE, violation rates) when
``agent_mask & fut_mask.all(-1)``: it has the full 12-frame future.
"""

from __future__ import annotations

from common.timegrid import FRAME_DT, FUTURE_FRAMES, PAST_FRAMES  # noqa: F401 - the window layout

CATEGORIES = ("Car", "Truck", "Bus", "Emergency", "Construction", "Trailer", "Motorcycle", "Bicycle",
              "Pedestrian", "Other")

TENSOR_KEYS = ("past", "past_mask", "fut", "fut_mask", "heading", "vel", "size", "category",
               "challenge", "agent_mask", "agent_id", "map", "has_map", "frame")


def eval_mask(batch: dict):
    """Agents with a full 12-frame future: the ones every metric is computed over. [B, N] bool."""
    return batch["agent_mask"] & batch["fut_mask"].all(-1)
