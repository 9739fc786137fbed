"""Run episodes in-process, in worker processes, or as Ray tasks; retry a failure once.

* ``workers=0``: in this process (debugging; a crash of the simulator ends the run, and the
  numbers match the worker runs only when this process was started with PYTHONHASHSEED=0).
* ``workers=N``: N spawned processes, each running one episode at a time (libsumo allows
  one simulation per process, so SUMO must not share a process with another run). A
  worker that dies or exceeds the episode timeout is killed and replaced, and a worker
  whose episode raised is replaced too (a failed SUMO start can leave libsumo unusable).
* ``ray_address``: Ray tasks on an existing cluster (``pip install prefcvae[ray]``).

A task is an :class:`~benchmarks.engine.episode.EpisodeSpec` (one episode, one row) or a
:class:`~benchmarks.engine.branches.BranchTask` (one episode seed's event branches, a list of
rows); its ``kind`` names the function that runs it (:data:`RUNNERS`). Every task ends in
``on_row`` calls: its rows, or after a second failure one error row. Rows arrive in completion
order; the report sorts them.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import wait
from pathlib import Path

from tqdm import tqdm

from benchmarks.engine.branches import run_branch_task
from benchmarks.engine.episode import EpisodeSpec, error_row, run_episode
from benchmarks.engine.mpc_agent import AgentCaches
from common.errors import InputError

MAX_ATTEMPTS = 2  # one retry
HASH_SEED = "0"
RUNNERS = {"episode": run_episode, "branches": run_branch_task}  # task kind -> what runs it


def _run(kind: str, spec_dict: dict, caches: AgentCaches) -> list[dict]:
    out = RUNNERS[kind](spec_dict, caches)
    return out if isinstance(out, list) else [out]


def _error(spec, message: str, attempts: int) -> dict:
    own = getattr(spec, "error_row", None)
    return own(message, attempts) if callable(own) else error_row(spec, message, attempts)


def _emit(rows: list[dict], attempts, on_row) -> None:
    for row in rows:
        row["attempts"] = attempts
        on_row(row)


@dataclass
class _Task:
    spec: EpisodeSpec  # or a BranchTask: anything with key, kind and to_dict()
    attempts: int = 0


def _worker_main(conn) -> None:
    """Worker process loop: receive a spec dict, send ("ok", row) or ("error", traceback)."""
    import torch

    torch.set_num_threads(1)  # one core per worker; the machine is shared
    caches = AgentCaches()  # predictors and planners live as long as the worker
    while True:
        msg = conn.recv()
        if msg is None:
            break
        try:
            conn.send(("ok", _run(*msg, caches)))
        except BaseException:  # noqa: BLE001 - report everything, the parent decides
            conn.send(("error", traceback.format_exc()))


class _Slot:
    """One worker process and the task it runs."""

    def __init__(self, ctx) -> None:
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child,), daemon=True)
        self.proc.start()
        child.close()
        self.task: _Task | None = None
        self.started = 0.0

    def give(self, task: _Task) -> None:
        self.task, self.started = task, time.monotonic()
        self.conn.send((task.spec.kind, task.spec.to_dict()))

    def stop(self, kill: bool = False) -> None:
        if kill:
            self.proc.kill()
        else:
            try:
                self.conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        self.proc.join(timeout=10)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()
        self.conn.close()


def _fail(task: _Task, message: str, queue: deque, on_row: Callable[[dict], None]) -> bool:
    """Requeue a failed task once; afterwards record its error row. True if recorded."""
    task.attempts += 1
    if task.attempts < MAX_ATTEMPTS:
        queue.appendleft(task)
        return False
    on_row(_error(task.spec, message, task.attempts))
    return True


def _run_inline(specs: Sequence[EpisodeSpec], on_row, bar) -> None:
    caches = AgentCaches()
    for spec in specs:
        for attempt in range(1, MAX_ATTEMPTS + 1):
            try:
                rows = _run(spec.kind, spec.to_dict(), caches)
            except Exception:  # noqa: BLE001
                if attempt == MAX_ATTEMPTS:
                    on_row(_error(spec, traceback.format_exc(), attempt))
                continue
            _emit(rows, attempt, on_row)
            break
        bar.update(1)


def _run_pool(specs: Sequence[EpisodeSpec], workers: int, on_row, bar, timeout_s: float) -> None:
    ctx = mp.get_context("spawn")  # fork would copy libsumo / torch state into the child
    # spawned children inherit os.environ: a fixed hash seed makes set/dict-of-str orders (and so
    # the float summation order of the MPC built from them) the same in every worker and every run
    os.environ["PYTHONHASHSEED"] = HASH_SEED
    queue = deque(_Task(s) for s in specs)
    slots = [_Slot(ctx) for _ in range(min(workers, len(queue)))]
    try:
        while queue or any(s.task for s in slots):
            for s in slots:
                if s.task is None and queue:
                    s.give(queue.popleft())
            busy = [s for s in slots if s.task]
            wait([s.conn for s in busy] + [s.proc.sentinel for s in busy], timeout=1.0)
            for i, s in enumerate(slots):
                if s.task is None:
                    continue
                msg, reason = None, None
                if s.conn.poll():
                    try:
                        msg = s.conn.recv()
                    except (EOFError, OSError):
                        reason = f"worker process died (exit code {s.proc.exitcode})"
                elif not s.proc.is_alive():
                    reason = f"worker process died (exit code {s.proc.exitcode})"
                elif time.monotonic() - s.started > timeout_s:
                    reason = f"episode timed out after {timeout_s:g} s (worker killed)"
                if msg is None and reason is None:
                    continue
                task, s.task = s.task, None
                if msg is not None and msg[0] == "ok":
                    _emit(msg[1], task.attempts + 1, on_row)
                    bar.update(1)
                    continue
                if _fail(task, msg[1] if msg is not None else reason, queue, on_row):
                    bar.update(1)
                s.stop(kill=reason is not None)  # a fresh process for whatever runs next
                slots[i] = _Slot(ctx)
    finally:
        for s in slots:
            s.stop(kill=s.task is not None)


_RAY_CACHES: AgentCaches | None = None  # per Ray worker process: its predictors and planners, built once


def node_checkpoint(path: str | None) -> str | None:
    """The checkpoint on this node: the driver's path, else the same file name in this node's install."""
    if path is None or Path(path).is_file():
        return path
    from predictor.api import DEFAULT_CHECKPOINT  # where the shipped checkpoints lie in this install

    local = DEFAULT_CHECKPOINT.with_name(Path(path).name)
    return str(local) if local.is_file() else path


def _ray_task(kind: str, spec_dict: dict) -> list[dict]:
    global _RAY_CACHES
    if _RAY_CACHES is None:
        import torch

        torch.set_num_threads(1)
        _RAY_CACHES = AgentCaches()
    # a node with its checkout elsewhere than the driver's finds the checkpoint in its own install
    if kind == "branches":
        spec_dict = {**spec_dict, "arms": [{**a, "checkpoint": node_checkpoint(a.get("checkpoint"))}
                                           for a in spec_dict["arms"]]}
    else:
        spec_dict = {**spec_dict, "checkpoint": node_checkpoint(spec_dict.get("checkpoint"))}
    return _run(kind, spec_dict, _RAY_CACHES)  # Ray reuses its worker processes: so do the caches


def _run_ray(specs: Sequence[EpisodeSpec], address: str, on_row, bar) -> None:
    try:
        import ray
    except ImportError as exc:
        raise InputError("--ray-address: Ray is not installed (pip install 'prefcvae[ray]')") from exc
    started = not ray.is_initialized()
    if started:
        # the hash seed of the workers makes their episodes those of local workers; "local" starts a
        # throw-away cluster on the local host, "auto" joins the one `ray start` runs here, "ray://host:10001" a remote one
        ray.init(address=address, runtime_env={"env_vars": {"PYTHONHASHSEED": HASH_SEED}}, log_to_driver=False)
    try:
        _collect_ray(ray, specs, on_row, bar)
    finally:
        if started:
            ray.shutdown()


def _collect_ray(ray, specs: Sequence[EpisodeSpec], on_row, bar) -> None:
    # Ray retries a crashed worker (max_retries) and a raised exception (retry_exceptions) once
    remote = ray.remote(num_cpus=1, max_retries=MAX_ATTEMPTS - 1, retry_exceptions=True)(_ray_task)
    refs = {remote.remote(s.kind, s.to_dict()): s for s in specs}
    while refs:
        done, _ = ray.wait(list(refs), num_returns=1)
        for ref in done:
            spec = refs.pop(ref)
            try:
                rows = ray.get(ref)  # Ray does not tell which attempt succeeded: attempts None
            except Exception:  # noqa: BLE001
                rows = [_error(spec, traceback.format_exc(), MAX_ATTEMPTS)]
            _emit(rows, rows[0].get("attempts") if rows[0].get("status") == "error" else None, on_row)
            bar.update(1)


def run_all(specs: Sequence[EpisodeSpec], on_row: Callable[[dict], None], workers: int = 0,
            ray_address: str | None = None, timeout_s: float = 900.0, progress: bool = True) -> None:
    """Run every task; ``on_row`` gets each of its rows (or its error row) as soon as it is done."""
    kind = specs[0].kind if specs else "episode"
    with tqdm(total=len(specs), desc="episodes" if kind == "episode" else "episode seeds", unit="task", disable=not progress, smoothing=0.1) as bar:
        if not specs:
            return
        if ray_address:
            _run_ray(specs, ray_address, on_row, bar)
        elif workers <= 0:
            _run_inline(specs, on_row, bar)
        else:
            _run_pool(specs, workers, on_row, bar, timeout_s)
