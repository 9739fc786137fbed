"""SUMO networks: plain-XML sources in sim/networks/<name>/, built with the wheel's netconvert.

The built ``.net.xml`` is cached in ``$PREFCVAE_CACHE/networks`` (default
``~/.cache/prefcvae/networks``) under a key hashing the source files and the netconvert
version, so editing a source rebuilds it on next use. Also reads a built network into
:class:`~sim.geometry.Lane` chains (lane -> internal junction lane -> next lane).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from common.errors import InputError
from sim.geometry import Lane, source_to_sink_paths

NETWORKS = Path(__file__).resolve().parent / "networks"
SOURCE_OPTIONS = {".nod.xml": "--node-files", ".edg.xml": "--edge-files", ".con.xml": "--connection-files",
                  ".typ.xml": "--type-files", ".tll.xml": "--tllogic-files"}


def sumo_home() -> Path:
    """SUMO_HOME of the eclipse-sumo wheel (its bin/ holds sumo and netconvert)."""
    import sumo

    return Path(sumo.SUMO_HOME)


def binary(name: str) -> str:
    """Path of a SUMO binary from the wheel."""
    path = sumo_home() / "bin" / name
    if not path.exists():
        raise InputError(f"SUMO binary {name!r} not found at {path} (is eclipse-sumo installed?)")
    return str(path)


def cache_dir() -> Path:
    return Path(os.environ.get("PREFCVAE_CACHE", Path.home() / ".cache" / "prefcvae")) / "networks"


def _sources(name: str) -> list[Path]:
    folder = NETWORKS / name
    files = sorted(p for p in folder.glob("*.xml") if any(p.name.endswith(s) for s in SOURCE_OPTIONS))
    if not files:
        raise InputError(f"no SUMO network sources in {folder}")
    return files


def build_network(name: str) -> Path:
    """The built .net.xml of network `name`, building it with netconvert when missing or stale."""
    files = _sources(name)
    digest = hashlib.sha256()
    import sumo

    digest.update(str(getattr(sumo, "__version__", "")).encode())
    for f in files:
        digest.update(f.name.encode() + f.read_bytes())
    out = cache_dir() / f"{name}-{digest.hexdigest()[:16]}.net.xml"
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    args = [binary("netconvert")]
    for f in files:
        args += [next(opt for suffix, opt in SOURCE_OPTIONS.items() if f.name.endswith(suffix)), str(f)]
    fd, tmp = tempfile.mkstemp(suffix=".net.xml", dir=out.parent)
    os.close(fd)
    args += ["--output-file", tmp, "--no-turnarounds", "true", "--offset.disable-normalization", "true",
             "--no-warnings", "true"]
    done = subprocess.run(args, capture_output=True, text=True, env={**os.environ, "SUMO_HOME": str(sumo_home())})
    if done.returncode != 0:
        os.unlink(tmp)
        first = (done.stderr.strip().splitlines() or ["netconvert failed"])[0]
        raise InputError(f"{NETWORKS / name}: netconvert: {first}")
    os.replace(tmp, out)
    return out


def lane_chains(net_file: Path) -> list[Lane]:
    """Every source-to-sink chain of (non-internal) lanes, joined through their junction lanes."""
    import sumolib

    net = sumolib.net.readNet(str(net_file), withInternal=True)
    lanes = {ln.getID(): ln for e in net.getEdges(withInternal=False) for ln in e.getLanes()}
    succ: dict[str, list[str]] = {k: [] for k in lanes}
    via: dict[tuple[str, str], str | None] = {}  # the junction lane joining two lanes, if any
    for k, ln in lanes.items():
        for con in ln.getOutgoing():
            to = con.getToLane().getID()
            if to in lanes and (k, to) not in via:  # SUMO keeps one connection per lane pair
                succ[k].append(to)
                via[(k, to)] = con.getViaLaneID() or None
    out = []
    for chain in source_to_sink_paths(succ):
        points = [np.array(lanes[chain[0]].getShape())]
        for prev, lane_id in zip(chain, chain[1:]):
            if via[(prev, lane_id)]:
                points.append(np.array(net.getLane(via[(prev, lane_id)]).getShape()))
            points.append(np.array(lanes[lane_id].getShape()))
        first = lanes[chain[0]]
        out.append(Lane(np.concatenate(points), first.getWidth(), first.getSpeed(), name="/".join(chain)))
    return out
