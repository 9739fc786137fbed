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
    source = gen.dump()
    compiler = os.environ.get("CC", "cc")
    key = hashlib.sha256("\n".join([ca.__version__, compiler, *FLAGS, source]).encode()).hexdigest()[:20]
    lib = cache_dir() / f"mpc_{key}.so"
    if not lib.is_file():
        if shutil.which(compiler) is None:
            warnings.warn(f"planner: no C compiler {compiler!r}: the MPC runs uncompiled (PlannerConfig.jit)",
                          RuntimeWarning, stacklevel=3)
            return None
        try:
            _compile(source, compiler, lib)
        except (OSError, subprocess.CalledProcessError) as exc:
            warnings.warn(f"planner: compiling the MPC failed ({exc}); it runs uncompiled", RuntimeWarning,
                          stacklevel=3)
            return None
    return {name: ca.external(name, str(lib)) for name in functions}


def _compile(source: str, compiler: str, lib: Path) -> None:
    """Write ``source`` and compile it into ``lib`` (atomically renamed into place)."""
    lib.parent.mkdir(parents=True, exist_ok=True)
    print(f"planner: compiling the MPC once for this machine -> {lib} (about a minute)", file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        src = Path(tmp) / "mpc_functions.c"
        src.write_text(source)
        out = Path(tmp) / lib.name
        subprocess.run([compiler, *FLAGS, str(src), "-o", str(out), "-lm"], check=True, capture_output=True)
        os.replace(out, lib)
