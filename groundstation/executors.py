"""Run many independent jobs on a process pool or a Dask cluster, with their lifecycle owned here.

The rule is that no worker outlives the command that started it:

* pool workers ask the kernel to send them SIGTERM when their parent dies (Linux
  ``PR_SET_PDEATHSIG``), so a benchmark killed with SIGKILL, or by a test's timeout, does not leave
  workers blocked forever on a queue with parent 1;
* any exception in the parent (KeyboardInterrupt included) terminates the workers at once rather
  than waiting for the queued jobs;
* workers ignore SIGINT: Ctrl-C in a terminal reaches the whole process group, and the parent alone
  decides (it terminates them), so the terminal shows one line, not one traceback per worker;
* a Dask LocalCluster listens on loopback only and is closed in ``finally``;
* Dask's own INFO chatter (its loggers write to stderr directly, and its teardown logs a
  ``CommClosedError`` traceback when workers leave) is held to warnings unless ``-v`` asked for
  debug output, in this process and in the LocalCluster's worker processes.

Results come back in job order whatever the completion order; a progress bar (tqdm, stderr) counts
completed jobs when asked for.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import logging
import os
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from typing import Any, TypeVar

from groundstation.errors import UserError
from groundstation.progress import progress_bar

__all__ = ["dask_module", "progress_bar", "run_dask", "run_pool", "terminate_pool"]

J = TypeVar("J")
R = TypeVar("R")

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
SCHEDULER_CONNECT_TIMEOUT_S = 30.0  # a --scheduler that does not answer by then is an error


def _die_with_parent(parent_pid: int) -> None:
    """Pool initializer: SIGTERM when the parent dies; ignore the terminal's SIGINT."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        except (OSError, AttributeError):
            pass  # no prctl: the parent's own cleanup (terminate on exception) still applies
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


def terminate_pool(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now: terminate its worker processes, drop queued jobs, reap the processes."""
    # ``_processes`` is the executor's own map pid -> Process: the public API only waits for jobs.
    processes = list(getattr(pool, "_processes", {}).values())
    for proc in processes:
        with contextlib.suppress(Exception):
            proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        with contextlib.suppress(Exception):
            proc.join(timeout=5.0)
            if proc.is_alive():
                proc.kill()
                proc.join(timeout=5.0)


def run_pool(
    fn: Callable[[J], R],
    jobs: Sequence[J],
    workers: int,
    *,
    during: Callable[[], None] | None = None,
    progress: bool = False,
    desc: str = "jobs",
) -> list[R]:
    """``[fn(j) for j in jobs]`` on ``workers`` processes (in this process when 1), in job order.

    ``during`` runs in this process while the workers compute (otherwise idle time).
    """
    if workers <= 1 or len(jobs) <= 1:
        results = []
        with progress_bar(len(jobs), progress, desc) as tick:
            for job in jobs:
                results.append(fn(job))
                tick()
        if during is not None:
            during()
        return results
    pool = ProcessPoolExecutor(
        max_workers=min(workers, len(jobs)), initializer=_die_with_parent, initargs=(os.getpid(),)
    )
    try:
        futures: list[Future[R]] = [pool.submit(fn, job) for job in jobs]
        if during is not None:
            during()
        with progress_bar(len(jobs), progress, desc) as tick:
            for future in as_completed(futures):
                future.result()  # the first failure stops the run (and the pool, below)
                tick()
        results = [f.result() for f in futures]
    except BaseException:
        terminate_pool(pool)
        raise
    pool.shutdown(wait=True)
    return results


def dask_module() -> Any:
    """``dask.distributed``, imported as an untyped module: dask is optional (strict mypy either way)."""
    return importlib.import_module("dask.distributed")


@contextlib.contextmanager
def _dask_logs_at_warning() -> Iterator[None]:
    """Dask's loggers at WARNING for the block (here and in workers spawned in it), unless debug."""
    if logging.getLogger("groundstation").getEffectiveLevel() <= logging.DEBUG:
        yield
        return
    loggers = [logging.getLogger(name) for name in ("distributed", "dask")]
    levels = [lg.level for lg in loggers]
    env_key = "DASK_LOGGING__DISTRIBUTED"  # read by distributed's import in a spawned worker
    env_before = os.environ.get(env_key)
    os.environ[env_key] = "warning"
    for lg in loggers:
        lg.setLevel(logging.WARNING)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)
        if env_before is None:
            os.environ.pop(env_key, None)
        else:
            os.environ[env_key] = env_before


def run_dask(
    fn: Callable[[J], R],
    jobs: Sequence[J],
    workers: int,
    *,
    scheduler: str | None = None,
    during: Callable[[], None] | None = None,
    progress: bool = False,
    desc: str = "jobs",
) -> list[R]:
    """The same on Dask: a LocalCluster of ``workers`` processes on loopback, or a given scheduler."""
    distributed = dask_module()
    with _dask_logs_at_warning():  # its INFO chatter and teardown tracebacks on stderr
        cluster: Any = None
        client: Any = None
        try:
            if scheduler:
                try:
                    client = distributed.Client(scheduler, timeout=SCHEDULER_CONNECT_TIMEOUT_S)
                except (OSError, ValueError, TypeError) as exc:  # unreachable, or not an address
                    raise UserError(
                        f"--scheduler: cannot reach a Dask scheduler at {scheduler!r} ({exc}); expected "
                        "the address of a running `dask scheduler`, e.g. tcp://127.0.0.1:8786"
                    ) from None
            else:
                cluster = distributed.LocalCluster(
                    n_workers=workers,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",  # servers bind loopback unless the user names an address
                    dashboard_address=None,
                )
                client = distributed.Client(cluster)
            futures = client.map(fn, list(jobs), pure=False)
            if during is not None:
                during()
            with progress_bar(len(jobs), progress, desc) as tick:
                for _future in distributed.as_completed(futures):
                    tick()
            results: list[R] = client.gather(futures)
            return results
        finally:
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()
