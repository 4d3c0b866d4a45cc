"""What the benchmarks share: one process pool for independent runs, and mean ± s.e.

``process_pool(workers)`` is a ``ProcessPoolExecutor`` of ``workers`` spawned processes, each
with one torch thread (``worker_init``): spawn, not fork, because a forked child of a process
that has used torch's threads can hang; one thread, because there is one process per core and
torch's own threads would fight them. Used by ``col_core.cycle``'s ``run_protocol`` and
``run_full_cycles`` and by ``col_core.bench.learn``'s ``_map`` (``col bench learn`` and
``col bench onpolicy``).

``mean_se(values)``: the mean and the standard error of the mean (sample std with ``ddof=1``
over sqrt(n); 0 for a single value), the one formula of the benchmark tables.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing

import numpy as np


def worker_init() -> None:
    """A pool process's initializer: one torch thread."""
    import torch

    torch.set_num_threads(1)  # one process per core; torch's own threads would fight them


def process_pool(workers: int) -> cf.ProcessPoolExecutor:
    """A pool of ``workers`` spawned processes with one torch thread each (use it in ``with``)."""
    if workers < 1:
        raise ValueError("workers must be >= 1")
    # spawn, not fork: a forked child of a process that has used torch's threads can hang.
    ctx = multiprocessing.get_context("spawn")
    return cf.ProcessPoolExecutor(workers, mp_context=ctx, initializer=worker_init)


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
