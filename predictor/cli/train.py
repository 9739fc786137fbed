"""`prefcvae train`: train a beta-AgentFormer (optionally with the PrefCVAE loss) into a run folder.

The loss, the run folder and resuming are described in ``predictor.training``. Distributed:
``torchrun --nproc_per_node 2 -m predictor.cli.train --data D --out R ...``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from common.cli import module_main
from predictor import checkpoint as ckpt
from predictor.config import Config, config_from_dict, load_config
from predictor.training import train

DESCRIPTION = "train a beta-AgentFormer (optionally with the PrefCVAE loss)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="data root holding label/<split>/ and map_0.1/")
    p.add_argument("--out", required=True, help="run folder (created; with --resume: continued)")
    p.add_argument("--preset", default="small", help="small | paper | mlp (predictor/configs/<name>.yaml)")
    p.add_argument("--config", help="YAML file applied on top of the preset (same sections)")
    p.add_argument("--use-rate", type=float, help="PrefCVAE use rate nu (0 = base model)")
    p.add_argument("--pref-weight", type=float, help="PrefCVAE weight lambda")
    p.add_argument("--eta", type=float, help="sigmoid sharpness eta of the oracle preference")
    p.add_argument("--nz", type=int, help="latent size")
    p.add_argument("--epochs", type=int)
    p.add_argument("--batch-size", type=int, help="windows per step")
    p.add_argument("--lr", type=float)
    p.add_argument("--seed", type=int)
    p.add_argument("--device", help="cpu | cuda | cuda:N")
    p.add_argument("--threads", type=int, help="torch CPU threads (1 lets two trainings share 2 cores)")
    p.add_argument("--max-windows", type=int, help="train on the first N windows only (tests, smoke runs)")
    p.add_argument("--val-windows", type=int, help="validate on the first N val windows only")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its newest checkpoint")
    p.add_argument("--init", help="fine-tune: start from this checkpoint's weights (and its model config)")


def config_from_args(args) -> Config:
    """The resolved config: preset, --config file, flags (with --resume: the run's saved config + flags)."""
    overrides = {
        "model": {"nz": args.nz},
        "train": {"epochs": args.epochs, "batch_size": args.batch_size, "lr": args.lr, "seed": args.seed,
                  "device": args.device, "threads": args.threads, "max_windows": args.max_windows,
                  "val_windows": args.val_windows},
        "pref": {"use_rate": args.use_rate, "weight": args.pref_weight, "eta": args.eta},
        "data": {"root": str(args.data)},
    }
    if getattr(args, "init", None):
        overrides["train"]["init"] = str(args.init)
    saved = Path(args.out) / "config.yaml"
    if args.resume and saved.is_file():
        import yaml

        cfg = config_from_dict(yaml.safe_load(saved.read_text()), str(saved))
        return load_config(cfg.preset, saved, overrides)
    cfg = load_config(args.preset, args.config, overrides)
    if cfg.train.init:  # the architecture must be the checkpoint's, whatever the preset says
        init = ckpt.read_checkpoint(cfg.train.init)
        cfg.model = dict(init["model_cfg"], arch=init["arch"])
    return cfg


def run(args) -> int:
    cfg = config_from_args(args)
    train(cfg, args.out, resume=args.resume)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point for ``python -m predictor.cli.train`` (what torchrun launches): the options of `prefcvae train`."""
    return module_main("prefcvae train", add_arguments, run, DESCRIPTION, argv)


if __name__ == "__main__":
    sys.exit(main())
