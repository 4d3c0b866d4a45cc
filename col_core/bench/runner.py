"""What the benchmarks share: one executor seam for independent runs, and mean ± s.e.

``parallel(fn, jobs, workers, ray=None, on_done=None)`` is the one way a benchmark runs its
independent jobs (seeds, participants, full cycles): in this process when ``workers == 1``,
else in ``pool(workers, ray)``, printing nothing itself (``on_done(k, n, result)`` is called as
each job finishes) and returning the results in the order of ``jobs``. ``pool`` is either

- ``process_pool(workers)``: a ``ProcessPoolExecutor`` of ``workers`` spawned processes, each
  with one torch thread (``worker_init``): spawn, not fork, because a forked child of a process
  that has used torch's threads can hang; one thread, because there is one process per core and
  torch's own threads would fight them; or
- ``RayExecutor(workers, address)`` (``ray`` given; the optional extra ``col[ray]``): each job a
  Ray task of one CPU that calls ``worker_init`` first, so a task computes exactly what a pool
  process computes (every job is seeded). ``address`` ``"local"`` starts a local Ray of
  ``workers`` CPUs (no dashboard) and shuts it down after; anything else (``auto``,
  ``HOST:PORT``, ``ray://HOST:10001``) joins that cluster, whose CPUs then set the parallelism.

Used by ``col_core.cycle``'s ``run_protocol`` and ``run_full_cycles`` and by
``col_core.bench.learn``'s ``_map`` (``col bench learn`` and ``col bench onpolicy``). Nothing
imports Ray until a ``RayExecutor`` is made (``require_ray`` names the extra when it is missing).

``mean_se(values)``: the mean and the standard error of the mean (sample std with ``ddof=1``
over sqrt(n); 0 for a single value), the one formula of the benchmark tables.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
import re
import time
from collections.abc import Callable, Sequence

import numpy as np

#: ``--ray`` without an address: a local Ray started (and stopped) by the bench.
LOCAL = "local"
RAY_EXTRA = "pip install 'col[ray]'"
_ADDRESS = re.compile(r"^(local|auto|(ray://)?[A-Za-z0-9.\-\[\]:]+:\d{1,5})$")


def worker_init() -> None:
    """A pool process's initializer (and every Ray task's first step): one torch thread."""
    import torch

    torch.set_num_threads(1)  # one process per core; torch's own threads would fight them


def process_pool(workers: int) -> cf.ProcessPoolExecutor:
    """A pool of ``workers`` spawned processes with one torch thread each (use it in ``with``)."""
    if workers < 1:
        raise ValueError("workers must be >= 1")
    # spawn, not fork: a forked child of a process that has used torch's threads can hang.
    ctx = multiprocessing.get_context("spawn")
    return cf.ProcessPoolExecutor(workers, mp_context=ctx, initializer=worker_init)


def require_ray():
    """``import ray``, or an ``ImportError`` that names the optional extra."""
    try:
        import ray
    except ImportError as e:
        raise ImportError(f"--ray needs Ray, the optional extra col[ray]: {RAY_EXTRA}") from e
    return ray


def check_ray_address(address: str) -> str:
    """``address`` if it is ``local``, ``auto``, ``HOST:PORT`` or ``ray://HOST:PORT``, else ``ValueError``."""
    if not _ADDRESS.match(address):
        raise ValueError(f"--ray ADDRESS: expected local, auto, HOST:PORT or ray://HOST:PORT, got {address!r} "
                         f"(put --ray after the positional arguments)")
    return address


def ray_alone(args: Sequence[str]) -> list[str]:
    """``args`` with ``--ray`` alone (no ADDRESS after it) as ``--ray local`` (``LOCAL``): the
    generated command lines' ``--ray [ADDRESS]``."""
    out = list(args)
    for i in reversed(range(len(out))):
        if out[i] == "--ray" and (i + 1 == len(out) or out[i + 1].startswith("-")):
            out.insert(i + 1, LOCAL)
    return out


def ray_init(workers: int, address: str = LOCAL) -> bool:
    """Connect to Ray (start a local one of ``workers`` CPUs for ``LOCAL``); True if this call did."""
    ray = require_ray()
    if ray.is_initialized():
        return False
    local = check_ray_address(address) == LOCAL
    # A Ray Client address (ray://) starts a server process per client on the head; on a busy
    # head that start can fail once (ConnectionAbortedError), so it is tried up to 3 times.
    attempts = 3 if address.startswith("ray://") else 1
    for attempt in range(1, attempts + 1):
        try:
            if local:  # "local", not None: None would join a Ray that someone started on this machine
                ray.init(address="local", num_cpus=workers, include_dashboard=False, configure_logging=False)
            else:  # a cluster: its CPUs set the parallelism; the nodes run the col installed on them
                ray.init(address=address, configure_logging=False)
            return True
        except Exception:
            ray.shutdown()  # a failed init leaves Ray half set up: the next init would fail too
            if attempt == attempts:
                raise
            time.sleep(2.0 * attempt)
    return True


def _ray_job(fn, args):
    """A Ray task's body: the pool process's initializer, then the job."""
    worker_init()
    return fn(args)


class RayExecutor(cf.Executor):
    """``concurrent.futures.Executor`` over Ray tasks of one CPU each (use it in ``with``)."""

    def __init__(self, workers: int, address: str = LOCAL):
        if workers < 1:
            raise ValueError("workers must be >= 1")
        self._ray = require_ray()
        self._started = ray_init(workers, address)
        self._task = self._ray.remote(num_cpus=1)(_ray_job)  # a lost node's task reruns: it is seeded

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        if kwargs or len(args) != 1:
            raise TypeError("RayExecutor.submit(fn, job): one positional job")
        return self._task.remote(fn, args[0]).future()

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
        self._started = False


def pool(workers: int, ray: str | None = None) -> cf.Executor:
    """The executor of a bench: ``process_pool(workers)``, or ``RayExecutor`` when ``ray`` is an address."""
    return process_pool(workers) if ray is None else RayExecutor(workers, ray)


def parallel(fn: Callable, jobs: Sequence, workers: int = 1, ray: str | None = None,
             on_done: Callable[[int, int, object], None] | None = None) -> list:
    """``[fn(job) for job in jobs]`` in this process (``workers == 1``, no Ray) or in ``pool``.

    ``fn`` must be a module-level function of one argument (it is pickled by reference);
    ``on_done(k, n, result)`` runs in this process as the k-th of n jobs finishes.
    """
    jobs, on_done = list(jobs), on_done or (lambda k, n, r: None)
    if workers < 1:
        raise ValueError("workers must be >= 1")
    if workers == 1 and ray is None:
        out = []
        for job in jobs:
            out.append(fn(job))
            on_done(len(out), len(jobs), out[-1])
        return out
    with pool(workers, ray) as ex:
        futures = [ex.submit(fn, job) for job in jobs]
        for k, f in enumerate(cf.as_completed(futures), 1):
            on_done(k, len(jobs), f.result())
        return [f.result() for f in futures]


def command_line(name: str, argv: list[str] | None) -> str:
    """The command that ran a bench, for its report: ``col bench NAME ARGS``."""
    import shlex
    import sys

    args = sys.argv[3:] if argv is None else list(argv)
    return f"col bench {name} {shlex.join(args)}".rstrip()


def mean_se(values) -> tuple[float, float]:
    """Mean and standard error of the mean (0 for a single value) of an iterable of numbers."""
    v = np.asarray(list(values), dtype=np.float64)
    se = float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else 0.0
    return float(v.mean()), se
