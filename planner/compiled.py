"""The NLP's functions compiled to machine code once per machine, cached on disk (``PlannerConfig.jit``).

CasADi's own ``jit`` recompiles for every new planner (tens of seconds each). Here the
functions the solver needs (``nlp_fg``, ``nlp_jac_fg``, ``nlp_grad``, ``nlp_hess_l``: what
``nlpsol(...).cache()`` lists) and the constraint function are written out as C, and the
shared library is named by the SHA-256 of that source and the compiler flags: the same
problem structure on the same CasADi reuses the library, any change of the formulation or
of a size (N, slots, discs, weights baked into the code) compiles a new one. The solvers
then take the compiled functions through nlpsol's ``cache`` option, so nothing else changes.

The cache lives in ``$PREFCVAE_CACHE/casadi`` (default ``~/.cache/prefcvae/casadi``); a
library is written to a temporary name and renamed, so concurrent workers never load half a
file. Compiling needs a C compiler (``$CC``, default ``cc``); without one the planner warns
once and runs the uncompiled functions; ``PREFCVAE_JIT=0`` turns compiling off altogether (the
test suite sets it: its many small planners would each compile).
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import casadi as ca

FLAGS = ("-O2", "-fPIC", "-shared")


def cache_dir() -> Path:
    """Where the compiled libraries are kept."""
    root = os.environ.get("PREFCVAE_CACHE") or Path.home() / ".cache" / "prefcvae"
    return Path(root) / "casadi"


def compiled(functions: dict[str, ca.Function]) -> dict[str, ca.Function] | None:
    """The functions (by name) loaded from a compiled library, compiling it first when it is not cached.

    None when ``PREFCVAE_JIT=0``; None and a warning when no C compiler is found or the compilation fails."""
    if os.environ.get("PREFCVAE_JIT", "1") == "0":
        return None
    gen = ca.CodeGenerator("mpc_functions.c", {"with_header": False, "casadi_real": "double"})
    for f in functions.values():
        gen.add(f)
    lib = library(gen.dump(), "mpc", FLAGS, "the MPC", "it runs uncompiled (PlannerConfig.jit)")
    return None if lib is None else {name: ca.external(name, str(lib)) for name in functions}


def library(source: str, stem: str, flags: tuple[str, ...], what: str, otherwise: str) -> Path | None:
    """The shared library compiled from the C ``source`` with ``flags``, from the cache when it is there
    (named by the SHA-256 of the source, the flags, the compiler, CasADi's version and, for flags that
    tune for the CPU, the CPU's identity). None and a warning (``what`` is compiled, ``otherwise`` what
    happens without it) when no C compiler is found or it fails."""
    compiler = os.environ.get("CC", "cc")
    tuned = [cpu_identity()] if any(f.startswith("-march=native") for f in flags) else []
    key = hashlib.sha256("\n".join([ca.__version__, compiler, *flags, *tuned, source]).encode()).hexdigest()[:20]
    lib = cache_dir() / f"{stem}_{key}.so"
    if lib.is_file():
        return lib
    if shutil.which(compiler) is None:
        warnings.warn(f"planner: no C compiler {compiler!r} for {what}: {otherwise}", RuntimeWarning, stacklevel=3)
        return None
    try:
        _compile(source, compiler, flags, lib, what)
    except (OSError, subprocess.CalledProcessError) as exc:
        warnings.warn(f"planner: compiling {what} failed ({exc}): {otherwise}", RuntimeWarning, stacklevel=3)
        return None
    return lib


def cpu_identity() -> str:
    """The CPU's model and feature flags (what ``-march=native`` compiles for; the platform's processor name where
    /proc/cpuinfo is missing)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or platform.machine()
    keep = [line for line in text.splitlines() if line.split(":")[0].strip() in ("model name", "flags", "Features")]
    return "\n".join(sorted(set(keep)))


def _compile(source: str, compiler: str, flags: tuple[str, ...], lib: Path, what: str) -> None:
    """Write ``source`` and compile it into ``lib`` (atomically renamed into place)."""
    lib.parent.mkdir(parents=True, exist_ok=True)
    print(f"planner: compiling {what} once for this machine -> {lib}", file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        src = Path(tmp) / f"{lib.stem}.c"
        src.write_text(source)
        out = Path(tmp) / lib.name
        subprocess.run([compiler, *flags, str(src), "-o", str(out), "-lm"], check=True, capture_output=True)
        os.replace(out, lib)
