"""Checkpoints: atomic writes, safe loading (``weights_only=True``), clear errors.

A checkpoint is a dict (only tensors, numbers, strings, lists, dicts) with

* ``format`` = ``"prefcvae-checkpoint"``, ``format_version``;
* ``arch`` (``"beta_agentformer"``, ``"mlp_cvae"``), ``model_version``, ``model_cfg``
  (constructor keyword arguments), ``state_dict``;
* ``config`` (the resolved training config, ``Config.to_dict()``), ``epoch``, ``metrics``;
* while training also ``optimizer``, ``scheduler``, ``rng`` (dropped by ``strip``).

* ``weights_sha256``: a content checksum of ``state_dict`` (names, dtypes, shapes, bytes).

``save_checkpoint(path, **state)`` writes it atomically (``common.atomic``: temp file + ``os.replace``)
with the checksum. Reading verifies it (a flipped byte inside a weight tensor is an error, not
a silently different model; a file without one, written before checksums, loads with a
warning) and refuses NaN/inf weights.
``load_checkpoint(path, device="cpu", arch=None) -> (model, info)`` rebuilds the model in eval
mode; a missing, corrupted, foreign (not ours), other-architecture or incompatible-version file
is an ``InputError`` naming the file and what is wrong.

``strip(src, dst)`` keeps only what inference needs (a few MB); its command is
``python -m predictor.cli.checkpoint strip IN OUT`` (and ``info FILE``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import warnings
from pathlib import Path

import torch

from common import atomic
from common.errors import InputError

FORMAT = "prefcvae-checkpoint"
FORMAT_VERSION = 1
TRAINING_ONLY = ("optimizer", "scheduler", "rng", "scaler")


def _short(text: str, limit: int = 120) -> str:
    """``text`` cut at a word boundary to at most ``limit`` characters (with an ellipsis when cut)."""
    text = " ".join(text.split())
    if len(text) <= limit:
        return text
    return text[:limit].rsplit(" ", 1)[0].rstrip(",;:") + " ..."


def model_version(arch: str) -> int:
    """The current code's version of an architecture (bumped when old weights stop fitting)."""
    if arch == "mlp_cvae":
        from predictor.model import mlp_cvae
        return mlp_cvae.MODEL_VERSION
    import predictor.model as pm
    return int(getattr(pm, "MODEL_VERSION", 1))


def build(arch: str, **cfg):
    """Construct a TrajectoryCVAE by architecture name; bad keyword arguments are an InputError."""
    from predictor.model import build_model

    try:
        return build_model(arch, **cfg)
    except TypeError as exc:
        raise InputError(f"model config for '{arch}': {exc}") from exc


def weights_checksum(state_dict: dict) -> str:
    """SHA-256 over every tensor's name, dtype, shape and bytes, in name order."""
    h = hashlib.sha256()
    for name in sorted(state_dict):
        t = state_dict[name].detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def save_checkpoint(path: str | Path, **state) -> None:
    """Write ``state`` (plus the format tag and, with weights, their checksum) to ``path`` atomically."""
    obj = {"format": FORMAT, "format_version": FORMAT_VERSION, **state}
    if "state_dict" in state:
        obj["weights_sha256"] = weights_checksum(state["state_dict"])
    atomic.write_with(path, lambda tmp: torch.save(obj, tmp))


def model_state(model, config: dict | None = None, **extra) -> dict:
    """The checkpoint fields describing a model: arch, version, constructor config, weights."""
    model = getattr(model, "module", model)  # unwrap DDP
    cfg = dict((config or {}).get("model", {}))
    arch = cfg.pop("arch", model.arch)
    if dataclasses.is_dataclass(getattr(model, "cfg", None)):
        # every constructor field, defaults included: a later change of a default cannot
        # silently rebuild a different model from these weights
        cfg = {**dataclasses.asdict(model.cfg), **cfg}
    return {"arch": arch, "model_version": model_version(arch), "model_cfg": cfg,
            "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
            "config": config or {}, **extra}


def read_checkpoint(path: str | Path, device: str = "cpu") -> dict:
    """Load and check the raw dict of a checkpoint (no model built)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: checkpoint not found")
    with open(path, "rb") as fh:
        head = fh.read(4)
    if not (head.startswith(b"PK\x03\x04") or head.startswith(b"\x80")):  # torch's zip, or a legacy pickle
        raise InputError(f"{path}: not a readable checkpoint (not a file torch.save wrote: it starts with {head!r})")
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:  # torch raises many types for truncated/foreign pickles
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        msg = f"{type(exc).__name__}: {first}" if first else type(exc).__name__
        raise InputError(f"{path}: not a readable checkpoint (corrupted or not saved by torch: {_short(msg)})") from exc
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise InputError(f"{path}: not a prefcvae checkpoint (no '{FORMAT}' format tag)")
    if state.get("format_version") != FORMAT_VERSION:
        raise InputError(f"{path}: checkpoint format version {state.get('format_version')} "
                         f"is not supported (this code reads {FORMAT_VERSION})")
    for key in ("arch", "model_version", "model_cfg", "state_dict"):
        if key not in state:
            raise InputError(f"{path}: checkpoint lacks '{key}'")
    _check_weights(path, state)
    return state


def _check_weights(path: Path, state: dict) -> None:
    """InputError on weights that are not tensors, fail their checksum, or hold NaN/inf."""
    weights = state["state_dict"]
    if not isinstance(weights, dict) or not all(isinstance(v, torch.Tensor) for v in weights.values()):
        raise InputError(f"{path}: state_dict is not a dict of tensors")
    stored = state.get("weights_sha256")
    if stored is None:
        warnings.warn(f"{path}: no weights checksum (an older checkpoint): integrity not verified", stacklevel=3)
    elif stored != weights_checksum(weights):
        raise InputError(f"{path}: weights do not match their checksum (the file is corrupted)")
    for name, t in weights.items():
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            raise InputError(f"{path}: weight tensor '{name}' holds NaN or inf")


def load_checkpoint(path: str | Path, device: str = "cpu", arch: str | None = None):
    """Rebuild the model of a checkpoint -> (model in eval mode, info dict without the weights)."""
    state = read_checkpoint(path, device)
    found = state["arch"]
    if arch is not None and found != arch:
        raise InputError(f"{path}: checkpoint is for architecture '{found}', expected '{arch}'")
    try:
        current = model_version(found)
    except ImportError as exc:
        raise InputError(f"{path}: architecture '{found}' is not available ({exc})") from exc
    if state["model_version"] != current:
        raise InputError(f"{path}: made for {found} model version {state['model_version']}, "
                         f"this code has version {current} (retrain or use matching code)")
    if not isinstance(state["model_cfg"], dict):
        raise InputError(f"{path}: model_cfg is not a dict")
    try:
        model = build(found, **state["model_cfg"])
    except Exception as exc:  # noqa: BLE001 - any bad constructor value (negative sizes, wrong types) is bad input
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{path}: cannot build architecture '{found}' from its model_cfg: {_short(first, 160)}") from None
    try:
        model.load_state_dict(state["state_dict"])
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        raise InputError(f"{path}: weights do not fit the {found} model ({_short(first, 160)})") from exc
    model.to(device).eval()
    info = {k: v for k, v in state.items() if k != "state_dict"}
    return model, info


def strip(src: str | Path, dst: str | Path) -> dict:
    """Copy a checkpoint without optimizer/scheduler/RNG state (what shipping needs)."""
    state = read_checkpoint(src)
    model, _ = load_checkpoint(src)  # the weights must fit the current code before we ship them
    small = {k: v for k, v in state.items()
             if k not in TRAINING_ONLY and k not in ("format", "format_version", "weights_sha256")}
    if dataclasses.is_dataclass(getattr(model, "cfg", None)):
        small["model_cfg"] = {**dataclasses.asdict(model.cfg), **state["model_cfg"]}
    small["state_dict"] = {k: v.contiguous().clone() for k, v in small["state_dict"].items()}
    save_checkpoint(dst, **small)
    return small
