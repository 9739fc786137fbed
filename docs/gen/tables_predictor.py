"""Tables of ``prefcvae evaluate`` reports: coverage at equal K, accuracy, the semantic dims, style inference."""

from __future__ import annotations

from pathlib import Path


def coverage(report: dict) -> str:
    """``prefcvae evaluate``'s coverage at equal K: minADE_K / minFDE_K (m), miss rate, per sampler."""
    cov = report["coverage"]
    ks = list(next(iter(cov.values())))
    out = ["| sampler | " + " | ".join(f"K = {k}" for k in ks) + " |", "|---|" + "---|" * len(ks)]
    for mode, by_k in cov.items():
        out.append(f"| {mode} | " + " | ".join(f"{v['minADE']:.3f} / {v['minFDE']:.3f}, miss {v['miss_rate']:.2f}"
                                            for v in by_k.values()) + " |")
    return "\n".join(out) + "\n"



def _ckpt(report: dict) -> str:
    """A shipped checkpoint by its name; any other by what it was fine-tuned from."""
    path = Path(report["checkpoint"])
    if path.parent.name == "checkpoints":
        return f"`{path.name}`"
    init = report.get("train_config", {}).get("train", {}).get("init")
    return f"fine-tuned from `{Path(init).name}` (not shipped)" if init else f"`{path.name}` (not shipped)"


def evaluate(reports: list) -> str:
    """One row per ``prefcvae evaluate`` report: accuracy, with or without the map."""
    out = ["| checkpoint | data | split | map | agents | minADE_5 / minFDE_5 (m) |", "|---|---|---|---|---:|---|"]
    for r in reports if isinstance(reports, list) else [reports]:
        out.append(f"| {_ckpt(r)} | `{r['data']}` | {r['split']} | {'yes' if r.get('use_map', True) else 'no'} | "
                   f"{r['n_agents']} | {r['minADE_5']:.3f} / {r['minFDE_5']:.3f} |")
    return "\n".join(out) + "\n"


def semantic_dims(reports: list) -> str:
    """Per semantic dim of each report: the traversal's range, monotonicity and violation rates (a model
    with several knobs named with its preference pairs' ``pair_rest``; reports from before it: independent)."""
    out = ["| checkpoint | minADE_5 / minFDE_5 (m) | dim | metric | traversal (mean per-agent min → max) | "
           "monotonic | VR agent / window / scene |", "|---|---|---|---|---|---|---|"]
    for r in reports if isinstance(reports, list) else [reports]:
        dims = r.get("per_dim") or {"0": {"dim": r["semantic_dim"], "metric": r["semantic_metric"],
                                          "metric_min": r["vel_min"], "metric_max": r["vel_max"],
                                          "monotonic": r["monotonic"], "vr_agent": r["vr_agent"],
                                          "vr_minibatch": r["vr_minibatch"], "vr_scene": r["vr_scene"]}}
        name = _ckpt(r)
        if len(dims) > 1:
            name += f" ({r['train_config']['pref'].get('pair_rest', 'independent')} pairs)"
        for d in dims.values():
            unit = "m/s" if d["metric"] == "average_velocity" else "m"
            out.append(f"| {name} | {r['minADE_5']:.3f} / {r['minFDE_5']:.3f} | {d['dim']} | {d['metric']} | "
                       f"{d['metric_min']:.2f} → {d['metric_max']:.2f} {unit} "
                       f"(range {d['metric_max'] - d['metric_min']:.2f}) | {'yes' if d['monotonic'] else 'no'} | "
                       f"{d['vr_agent']:.4f} / {d['vr_minibatch']:.4f} / {d['vr_scene']:.3f} |")
    return "\n".join(out) + "\n"


def style(report: dict) -> str:
    """An evaluate report's ``style`` block: does the inferred level recover the true style?"""
    st = report["style"]
    n = {b: sum(1 for p in st["points"] if p[2] == b) for b in ("highway", "sumo")}
    ref = st.get("reference_spearman") or {"all": None, "by_backend": {}}

    def rho(x):
        return "–" if x is None else f"{x:.2f}"

    acc = st["accuracy"]
    out = ["| backend | vehicles | Spearman ρ, inferred level (own past) vs true style | the same, reference past | "
           "Spearman ρ, mean observed speed vs true style |", "|---|---:|---:|---:|---:|"]
    for b, name in (("highway", "highway-env"), ("sumo", "SUMO")):
        out.append(f"| {name} | {n[b]} | {rho(st['by_backend'][b])} | {rho(ref['by_backend'].get(b))} | "
                   f"{rho(st['speed_spearman'][b])} |")
    out.append(f"| **all** | {st['n_vehicles']} | {rho(st['style_spearman'])} | {rho(ref['all'])} | |")
    out += ["", f"Futures at the inferred level against the prior mode ({st['n_windows']} windows of vehicles with a "
            "belief, K = 1): minADE_1 / minFDE_1 " + ", ".join(
                f"`{m}` {acc[m]['minADE_1']:.3f} / {acc[m]['minFDE_1']:.3f} m" for m in acc) + "."]
    return "\n".join(out) + "\n"


def style_traffic(report: dict) -> str:
    """``python -m benchmarks.research.style_traffic``: the three rank correlations with the true style per backend
    and traffic density."""
    def cell(c):
        return f"{c['rho']:.2f} [{c['lo']:.2f}, {c['hi']:.2f}]"

    out = ["| scenario | density | vehicles | mean speed (the bound) | level, own past (`inferred` mode) | "
           "level, reference past |", "|---|---:|---:|---|---|---|"]
    for r in report["rows"]:
        out.append(f"| {report['scenarios'][r['backend']]} | {r['density']:g} | {r['n_vehicles']} | "
                   f"{cell(r['speed'])} | "
                   f"{cell(r['own'])} | {cell(r['reference'])} |")
    return "\n".join(out) + "\n"



def use_rate(rows: list) -> str:
    """``python -m benchmarks.study.hyperparameters --study use_rate``'s rows (its CSV): per use rate ν, the
    agent-wise violation rate, accuracy and the traversal's range (the mean over seeds where there are several)."""
    by: dict[float, list[dict]] = {}
    for r in rows:
        by.setdefault(float(r["use_rate"]), []).append(r)

    def mean(rs: list[dict], key: str) -> float:
        return sum(float(r[key]) for r in rs) / len(rs)

    out = ["| use rate ν | runs | VR agent-wise | minADE_5 / minFDE_5 (m) | traversal (m/s) | monotonic |",
           "|---:|---:|---:|---|---|---|"]
    for nu, rs in sorted(by.items()):
        mono = sum(r["monotonic"] == "True" for r in rs)
        out.append(f"| {nu:g} | {len(rs)} | {100 * mean(rs, 'vr_agent'):.2f} % | {mean(rs, 'minADE_5'):.2f} / "
                   f"{mean(rs, 'minFDE_5'):.2f} | {mean(rs, 'vel_min'):.2f} → {mean(rs, 'vel_max'):.2f} | "
                   f"{mono} of {len(rs)} |")
    return "\n".join(out) + "\n"
