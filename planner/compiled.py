"""The NLP's functions compiled to machine code once per machine, cached on disk (``PlannerConfig.jit``).

CasADi's own ``jit`` recompiles for every new planner (tens of seconds each). Here the
functions the solver needs (``nlp_fg``, ``nlp_jac_fg``, ``nlp_grad``, ``nlp_hess_l``: what
``nlpsol(...).cache()`` lists) and the constraint function are written out as C, and the
shared library is named by the SHA-256 of that source and the compiler flags: the same
problem structure on the same CasADi reuses the library, any change of the formulation or
of a size (N, slots, discs, weights baked into the code) compiles a new one. The solvers
then take the compiled functions through nlpsol's ``cache`` option, so nothing else changes.

The cache lives in ``$PREFCVAE_CACHE/casadi`` (default ``~/.cache/prefcvae/casadi``). Compiling
holds an exclusive lock on ``compile.lock`` there (``fcntl.flock``): parallel workers that miss
the same library wait for the first one's compile and then load its library, so a machine
compiles each library once. A library is written to a temporary name and renamed, so no process
ever loads half a file. Compiling needs a C compiler (``$CC``, default ``cc``); without one the
planner warns once and runs the uncompiled functions; ``PREFCVAE_JIT=0`` turns compiling of the
NLP's functions off altogether (the test suite sets it: its many small planners would each
compile).

Every compile, and every wait for another process's compile, is recorded in :data:`RECORDS`
(:class:`CompileRecord`); ``with watch() as log:`` collects those of a block, e.g. around the
first ``MPCPlanner(...)`` of a run, to say that it compiled and how long it took.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

FLAGS = ("-O2", "-fPIC", "-shared")
LOCK_NAME = "compile.lock"  # in cache_dir(): held while a library is compiled


@dataclass(frozen=True)
class CompileRecord:
    """A library this process needed and did not find in the cache."""

    library: str  # its path
    what: str  # what it holds ("the MPC", "the riccati QP solver")
    seconds: float  # wall time: of the compile, or of the wait for another process's compile
    compiled: bool  # True: this process compiled it; False: another process did while this one waited


RECORDS: list[CompileRecord] = []  # every compile and wait of this process, in order


@contextlib.contextmanager
def watch() -> Iterator[list[CompileRecord]]:
    """``with watch() as log:`` -- ``log`` holds the :class:`CompileRecord` of the compiles and waits
    inside the block (filled as it runs, complete when it ends)."""
    start = len(RECORDS)
    log: list[CompileRecord] = []
    try:
        yield log
    finally:
        log.extend(RECORDS[start:])


def compiler() -> str:
    """The C compiler's command (``$CC``, default ``cc``)."""
    return os.environ.get("CC", "cc")


def compiler_found() -> bool:
    """Whether the C compiler is on the PATH."""
    return shutil.which(compiler()) is not None


def jit_enabled() -> bool:
    """Whether the NLP's functions may be compiled at all (``PREFCVAE_JIT`` is not ``0``)."""
    return os.environ.get("PREFCVAE_JIT", "1") != "0"


def cache_dir() -> Path:
    """Where the compiled libraries are kept."""
    root = os.environ.get("PREFCVAE_CACHE") or Path.home() / ".cache" / "prefcvae"
    return Path(root) / "casadi"


def compiled(functions: dict[str, ca.Function]) -> dict[str, ca.Function] | None:
    """The functions (by name) loaded from a compiled library, compiling it first when it is not cached.

    None when ``PREFCVAE_JIT=0``; None and a warning when no C compiler is found or the compilation fails."""
    if not jit_enabled():
        return None
    gen = ca.CodeGenerator("mpc_functions.c", {"with_header": False, "casadi_real": "double"})
    for f in functions.values():
        gen.add(f)
    lib = library(gen.dump(), "mpc", FLAGS, "the MPC", "it runs uncompiled (PlannerConfig.jit)")
    return None if lib is None else {name: ca.external(name, str(lib)) for name in functions}


def library_path(source: str, stem: str, flags: tuple[str, ...]) -> Path:
    """Where the library of the C ``source`` compiled with ``flags`` is cached: named by the SHA-256 of the
    source, the flags, the compiler, CasADi's version and, for flags that tune for the CPU, the CPU's
    identity."""
    tuned = [cpu_identity()] if any(f.startswith("-march=native") for f in flags) else []
    key = hashlib.sha256("\n".join([ca.__version__, compiler(), *flags, *tuned, source]).encode()).hexdigest()[:20]
    return cache_dir() / f"{stem}_{key}.so"


def library(source: str, stem: str, flags: tuple[str, ...], what: str, otherwise: str) -> Path | None:
    """The shared library compiled from the C ``source`` with ``flags`` (:func:`library_path`), from the cache
    when it is there, else compiled under the cache's lock (a process that finds the lock held waits, then
    takes the library the holder compiled). None and a warning (``what`` is compiled, ``otherwise`` what
    happens without it) when no C compiler is found or it fails."""
    lib = library_path(source, stem, flags)
    if lib.is_file():
        return lib
    if not compiler_found():
        warnings.warn(f"planner: no C compiler {compiler()!r} for {what}: {otherwise}", RuntimeWarning, stacklevel=3)
        return None
    lib.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with _locked(lib.parent / LOCK_NAME):
        if lib.is_file():  # compiled by the process that held the lock
            RECORDS.append(CompileRecord(str(lib), what, time.perf_counter() - start, compiled=False))
            return lib
        start = time.perf_counter()
        try:
            _compile(source, compiler(), flags, lib, what)
        except (OSError, subprocess.CalledProcessError) as exc:
            warnings.warn(f"planner: compiling {what} failed ({exc}): {otherwise}", RuntimeWarning, stacklevel=3)
            return None
        RECORDS.append(CompileRecord(str(lib), what, time.perf_counter() - start, compiled=True))
    return lib


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``path`` (created when missing) for the block; waits while another
    process holds it. The lock goes with the file descriptor, so a process that dies releases it."""
    with open(path, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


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
    print(f"planner: compiling {what} once -> {lib}", file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        src = Path(tmp) / f"{lib.stem}.c"
        src.write_text(source)
        out = Path(tmp) / lib.name
        subprocess.run([compiler, *flags, str(src), "-o", str(out), "-lm"], check=True, capture_output=True)
        os.replace(out, lib)
