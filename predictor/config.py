"""The one config system of training: YAML presets -> dataclasses, then a user file, then CLI flags.

A config has four sections (plus the preset name):

* ``model`` — keyword arguments of the model constructor plus ``arch`` (passed to
  ``predictor.checkpoint.build``); its allowed keys are the ones of the chosen preset file.
* ``train`` — :class:`TrainConfig` (optimiser, losses, epochs, run options).
* ``pref`` — :class:`predictor.prefcvae.PrefConfig` (lambda, use rate nu, eta, z range, dims, pair_rest).
* ``data`` — :class:`DataConfig` (arguments of ``predictor.data.TrajectoryDataset``).

Presets live in ``predictor/configs/<name>.yaml`` (``small``, ``paper``, ``mlp``). An unknown
key anywhere is an :class:`InputError` naming the key and the file.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from common import atomic
from common.errors import InputError
from predictor.metrics import SEMANTIC_METRICS
from predictor.prefcvae import PAIR_REST, PrefConfig, SemanticDim

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
PRESETS = ("small", "paper", "mlp")


@dataclass
class TrainConfig:
    """Optimisation and run options."""

    epochs: int = 30
    batch_size: int = 8  # windows per step
    lr: float = 1e-4
    weight_decay: float = 0.0
    lr_step: int = 10  # epochs between learning-rate decays (AgentFormer: x0.5 every 10)
    lr_gamma: float = 0.5
    grad_clip: float = 10.0
    seed: int = 0
    device: str = "cpu"
    threads: int = 0  # torch threads (0 = torch's default)
    sample_k: int = 5  # K of the best-of-K variety loss
    recon_weight: float = 1.0
    kl_weight: float = 1.0
    kl_min_clip: float = 2.0
    variety_weight: float = 1.0
    keep_last: int = 3  # per-epoch checkpoints kept
    max_windows: int = 0  # train on the first N windows only (0 = all; for tests and smoke runs)
    val_windows: int = 0  # fast validation on the first N val windows (0 = all)
    val_every: int = 1  # epochs between validations
    amp: bool = True  # autocast mixed precision on CUDA
    log_every: int = 50  # steps between CSV/TensorBoard rows
    init: str = ""  # fine-tune: start from this checkpoint's weights (its model section is used)


@dataclass
class DataConfig:
    """Where the windows come from (``predictor.data.TrajectoryDataset`` arguments)."""

    root: str = ""
    train_split: str = "train"
    val_split: str = "val"
    map_patch: int = 32
    map_extent: float = 40.0
    use_map: bool = True
    max_agents: int | None = None
    train_scenes: list[str] | None = None  # restrict a split to these scenes (tests, smoke runs)
    val_scenes: list[str] | None = None


@dataclass
class Config:
    """A full, resolved training config."""

    preset: str = "small"
    model: dict[str, Any] = field(default_factory=dict)
    train: TrainConfig = field(default_factory=TrainConfig)
    pref: PrefConfig = field(default_factory=PrefConfig)
    data: DataConfig = field(default_factory=DataConfig)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["pref"]["z_range"] = list(d["pref"]["z_range"])
        return d


def _read_yaml(path: Path) -> dict:
    if not path.is_file():
        raise InputError(f"{path}: config file not found")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from exc
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a mapping of sections at the top level")
    return data


def _coerce(value, default, where: str):
    """Coerce YAML/CLI values to the type of the dataclass default (ints to floats etc.)."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise InputError(f"{where}: expected true/false, got {value!r}")
        return value
    if isinstance(default, float) and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if isinstance(default, int) and not isinstance(value, int):
        raise InputError(f"{where}: expected an integer, got {value!r}")
    return value


def _merge_dataclass(obj, values: dict, section: str, source: str):
    names = {f.name for f in dataclasses.fields(obj)}
    for key, value in values.items():
        if key not in names:
            raise InputError(f"{source}: unknown key '{section}.{key}' (known: {', '.join(sorted(names))})")
        if section == "pref" and key == "dims":
            value = _parse_dims(value, source)
        elif section == "pref" and key == "z_range":
            if not (isinstance(value, list | tuple) and len(value) == 2 and 0 < value[0] < value[1] < 1):
                raise InputError(f"{source}: pref.z_range must be [z_min, z_max] with 0 < z_min < z_max < 1")
            value = (float(value[0]), float(value[1]))
        elif value is not None:
            value = _coerce(value, getattr(obj, key), f"{source}: {section}.{key}")
        setattr(obj, key, value)


def _positive(value, where: str) -> float:
    """``value`` as a finite number > 0, else an InputError naming ``where``."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        out = math.nan
    if not (math.isfinite(out) and out > 0):
        raise InputError(f"{where} must be a positive number, got {value!r}")
    return out


def _parse_dims(value, source: str) -> list[SemanticDim]:
    if not isinstance(value, list) or not value:
        raise InputError(f"{source}: pref.dims must be a non-empty list of {{dim, metric[, weight]}}")
    dims = []
    for i, item in enumerate(value):
        if isinstance(item, SemanticDim):
            dims.append(item)
            continue
        if not isinstance(item, dict) or set(item) - {"dim", "metric", "weight", "eta"}:
            raise InputError(f"{source}: pref.dims[{i}] must be a mapping with keys dim, metric (and weight, eta)")
        weight = _positive(item.get("weight", 1.0), f"{source}: pref.dims[{i}].weight")
        eta = None if item.get("eta") is None else _positive(item["eta"], f"{source}: pref.dims[{i}].eta")
        sd = SemanticDim(int(item.get("dim", 0)), str(item.get("metric", "average_velocity")), weight, eta)
        if sd.metric not in SEMANTIC_METRICS:
            raise InputError(f"{source}: pref.dims[{i}].metric '{sd.metric}' unknown "
                             f"(known: {', '.join(SEMANTIC_METRICS)})")
        dims.append(sd)
    return dims


def _apply(cfg: Config, data: dict, source: str, model_keys: set[str] | None) -> None:
    for section, values in data.items():
        if section == "preset":
            continue
        if section not in ("model", "train", "pref", "data"):
            raise InputError(f"{source}: unknown key '{section}' (sections: model, train, pref, data)")
        if values is None:
            continue
        if not isinstance(values, dict):
            raise InputError(f"{source}: section '{section}' must be a mapping")
        if section == "model":
            for key in values:
                if model_keys is not None and key not in model_keys:
                    raise InputError(f"{source}: unknown key 'model.{key}' for preset '{cfg.preset}' "
                                     f"(known: {', '.join(sorted(model_keys))})")
            cfg.model.update(values)
        else:
            _merge_dataclass(getattr(cfg, section), values, section, source)


def load_config(preset: str = "small", file: str | Path | None = None,
                overrides: dict[str, dict[str, Any]] | None = None) -> Config:
    """Preset YAML, then the user ``file``, then ``overrides`` ({section: {key: value}}); validated."""
    if preset not in PRESETS:
        raise InputError(f"--preset: unknown preset '{preset}' (known: {', '.join(PRESETS)})")
    cfg = Config(preset=preset)
    base = CONFIG_DIR / f"{preset}.yaml"
    _apply(cfg, _read_yaml(base), str(base), None)
    model_keys = set(cfg.model)
    if file is not None:
        _apply(cfg, _read_yaml(Path(file)), str(file), model_keys)
    if overrides:
        _apply(cfg, {k: {kk: vv for kk, vv in v.items() if vv is not None} for k, v in overrides.items()},
               "command line", model_keys)
    validate(cfg)
    return cfg


def validate(cfg: Config) -> None:
    """Cross-field checks (a semantic dim must exist, rates are probabilities)."""
    nz = int(cfg.model.get("nz", 2))
    for i, sd in enumerate(cfg.pref.dims):
        if not 0 <= sd.dim < nz:
            raise InputError(f"config: pref.dims[{i}].dim = {sd.dim} outside the latent (nz = {nz})")
    if cfg.pref.pair_rest not in PAIR_REST:
        raise InputError(f"config: pref.pair_rest = {cfg.pref.pair_rest!r} must be one of {', '.join(PAIR_REST)}")
    if not 0.0 <= cfg.pref.use_rate <= 1.0:
        raise InputError(f"config: pref.use_rate = {cfg.pref.use_rate} must be in [0, 1]")
    if cfg.train.epochs < 1 or cfg.train.batch_size < 1:
        raise InputError("config: train.epochs and train.batch_size must be >= 1")


def config_from_dict(d: dict, source: str = "checkpoint") -> Config:
    """Rebuild a Config from ``Config.to_dict()`` output (as stored in runs and checkpoints)."""
    cfg = Config(preset=d.get("preset", "small"), model=dict(d.get("model", {})))
    _apply(cfg, {k: v for k, v in d.items() if k != "model"}, source, None)
    return cfg


def save_config(cfg: Config, path: Path) -> None:
    """Write the resolved config as YAML, atomically."""
    atomic.write_text(path, yaml.safe_dump(cfg.to_dict(), sort_keys=False))
