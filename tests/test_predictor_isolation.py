"""One agent's bad values spoil only that agent; far agents do not move near ones; big coordinates keep accuracy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from common.errors import InputError
from predictor import api
from predictor.api import Predictor
from predictor.inputs import INTERACTION_RANGE, interaction_groups

SIM_CKPT = Path(api.__file__).resolve().parent / "checkpoints" / "sim-prefcvae.pt"


@pytest.fixture(scope="module")
def model() -> Predictor:
    return Predictor.from_checkpoint(SIM_CKPT)


def traffic(n: int = 4, origin=(500.0, 20.0)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n cars 12 m apart on two lanes at 20-26 m/s: history [n, 4, 2], headings [n, 4], sizes [n, 2]."""
    t = np.arange(-3, 1) * 0.5
    speeds = 20.0 + 2.0 * np.arange(n)
    x = origin[0] + 12.0 * np.arange(n)[:, None] + speeds[:, None] * t
    y = origin[1] + 4.0 * (np.arange(n)[:, None] % 2) + 0 * t
    return np.stack([x, y], -1), np.zeros((n, 4)), np.tile([4.5, 1.9], (n, 1))


def predict(p, hist, heads, sizes, mode="controlled"):
    return p.predict(hist, mode, 3, headings=heads, sizes=sizes)


@pytest.mark.parametrize("spoil", ["nan-heading", "nan-size", "inf-position", "huge-position", "unobserved"])
def test_a_bad_agent_gets_nan_and_leaves_the_others_unchanged(model, spoil):
    hist, heads, sizes = traffic(4)
    alone = predict(model, np.delete(hist, 2, 0), np.delete(heads, 2, 0), np.delete(sizes, 2, 0))
    if spoil == "nan-heading":
        heads[2, -1] = np.nan
    elif spoil == "nan-size":
        sizes[2, 0] = np.nan
    elif spoil == "inf-position":
        hist[2, 1, 0] = np.inf
    elif spoil == "huge-position":
        hist[2] = 1e300
    else:
        hist[2] = np.nan
    if spoil == "unobserved":  # documented: nothing observed, nothing to say (no warning)
        out = predict(model, hist, heads, sizes)
    else:
        with pytest.warns(RuntimeWarning, match=r"agents \[2\]"):
            out = predict(model, hist, heads, sizes)
    assert np.isnan(out[2]).all()
    np.testing.assert_array_equal(np.delete(out, 2, 0), alone)


def test_an_agent_beyond_the_interaction_range_does_not_move_the_others(model):
    hist, heads, sizes = traffic(3)
    near = predict(model, hist, heads, sizes)
    far = hist[:1] + [1000.0, 0.0]
    both = predict(model, np.concatenate([hist, far]), np.concatenate([heads, heads[:1]]),
                   np.concatenate([sizes, sizes[:1]]))
    np.testing.assert_allclose(both[:3], near, atol=1e-4)
    assert np.isfinite(both[3]).all()
    # within the range it is one window: the neighbour does change the futures (the model interacts)
    close = predict(model, np.concatenate([hist, hist[:1] + [0.0, 8.0]]), np.concatenate([heads, heads[:1]]),
                    np.concatenate([sizes, sizes[:1]]))
    assert np.abs(close[:3] - near).max() > 1e-3


def test_groups_are_single_linkage_at_the_range():
    pos = np.array([[0.0, 0], [40, 0], [80, 0], [200, 0]])
    groups = interaction_groups(pos)
    assert [g.tolist() for g in groups] == [[0, 1, 2], [3]] and INTERACTION_RANGE == 50.0


@pytest.mark.parametrize("offset", [1e6, 1e7])
def test_map_frame_coordinates_lose_no_accuracy(model, offset):
    hist, heads, sizes = traffic(3, origin=(0.0, 0.0))
    ref = predict(model, hist, heads, sizes)
    moved = predict(model, hist + offset, heads, sizes) - offset
    assert np.abs(moved - ref).max() < 0.01  # 1 cm (float32 world coordinates would lose 0.5 m at 1e7)


@pytest.mark.parametrize("kwargs, message", [
    ({"k": 2.7}, "k: expected an integer"),
    ({"k": "3"}, "k: expected an integer"),
    ({"k": float("nan")}, "k: expected an integer"),
    ({"k": True}, "k: expected an integer"),
    ({"history": [[["a", "b"]] * 4]}, "history: expected a numeric array"),
    ({"sizes": np.array([[-4.5, 1.9], [4.5, 1.9], [4.5, 1.9]])}, "sizes must be > 0"),
    ({"mode": "random", "levels": [0.1, 0.5, 0.9]}, "levels are only used by mode 'controlled'"),
    ({"mode": "cv", "levels": [0.1, 0.5, 0.9]}, "levels are only used"),
    ({"levels": [0.1, 0.5, 1.5]}, r"levels must lie in \[0, 1\]"),
])
def test_call_errors_are_input_errors(model, kwargs, message):
    hist, heads, sizes = traffic(3)
    args = {"history": hist, "mode": "controlled", "k": 3, "headings": heads, "sizes": sizes, **kwargs}
    with pytest.raises(InputError, match=message):
        model.predict(**args)
