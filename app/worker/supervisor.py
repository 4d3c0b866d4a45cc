"""``WorkerSupervisor``: starts the worker process for one run, restarts it with backoff when it
dies, and stops it without leaving zombies."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Self


class WorkerSupervisor:
    """Runs ``python -m app.worker`` for one run; restarts it when it dies; stops it cleanly.

    A daemon thread polls the process every 0.2 s. Any exit the supervisor did not ask for is
    restarted after a backoff of 0.5 s, doubling to 5 s, back to 0.5 s once a process has stayed
    up 30 s. ``restarts`` counts restarts for the current run (``switch_run`` resets it). The
    worker's output goes to ``<ckpt_dir>/worker.log``. All methods are thread-safe.
    """

    POLL_S, BACKOFF_MIN, BACKOFF_MAX, STABLE_S, TERM_WAIT_S = 0.2, 0.5, 5.0, 30.0, 10.0

    def __init__(self, db_url: str, run_id: int, ckpt_dir: str | os.PathLike,
                 python: str = sys.executable, extra_args=()):
        self.db_url, self.run_id, self.ckpt_dir = db_url, int(run_id), Path(ckpt_dir)
        self.python, self.extra_args = python, tuple(str(x) for x in extra_args)
        self.restarts, self.last_exit_code = 0, None
        self._ctl = threading.RLock()  # serialises start / stop / switch_run
        self._lock = threading.Lock()  # the process handle and counters (shared with the watcher)
        self._proc: subprocess.Popen | None = None
        self._logf = None
        self._started_at = 0.0
        self._halt = threading.Event()
        self._thread: threading.Thread | None = None

    # ---------------------------------------------------------------- public
    def command(self) -> list[str]:
        return [self.python, "-m", "app.worker", "--db", self.db_url, "--run-id", str(self.run_id),
                "--ckpt-dir", str(self.ckpt_dir), "--parent-pid", str(os.getpid()), *self.extra_args]

    def start(self) -> None:
        """Start the worker and its watcher (no-op if running)."""
        with self._ctl:
            if self._thread is not None:
                return
            self._halt.clear()
            with self._lock:
                self._spawn()
            self._thread = threading.Thread(target=self._watch, name="worker-supervisor", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """SIGTERM, wait up to ``TERM_WAIT_S`` (10 s: the worker saves what it learnt since its last
        version, which takes seconds on a loaded machine), then SIGKILL; always reaps the process."""
        with self._ctl:
            self._halt.set()  # first, so that the watcher restarts nothing
            thread, self._thread = self._thread, None
            if thread is not None:
                thread.join()
            with self._lock:
                proc, self._proc = self._proc, None
                if proc is not None:
                    self.last_exit_code = _terminate(proc, self.TERM_WAIT_S)
                self._close_log()

    def switch_run(self, run_id: int, ckpt_dir: str | os.PathLike) -> None:
        """Stop the worker of the current run and start one for ``run_id``."""
        with self._ctl:
            self.stop()
            with self._lock:
                self.run_id, self.ckpt_dir = int(run_id), Path(ckpt_dir)
                self.restarts, self.last_exit_code = 0, None
            self.start()

    @property
    def alive(self) -> bool:
        with self._lock:
            return self._proc is not None and self._proc.poll() is None

    @property
    def pid(self) -> int | None:
        with self._lock:
            return None if self._proc is None else self._proc.pid

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---------------------------------------------------------------- internals
    def _spawn(self) -> None:
        self.ckpt_dir.mkdir(parents=True, exist_ok=True)
        self._close_log()
        self._logf = open(self.ckpt_dir / "worker.log", "ab")  # noqa: SIM115 (open while the child runs)
        env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
        root = str(Path(__file__).resolve().parents[2])  # so that `-m app.worker` imports uninstalled
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        try:
            # Own session: a Ctrl-C in the server's terminal reaches the server, which stops us.
            self._proc = subprocess.Popen(self.command(), stdin=subprocess.DEVNULL, stdout=self._logf,
                                          stderr=subprocess.STDOUT, env=env, start_new_session=True)
        except OSError as e:
            self._logf.write(f"supervisor: cannot start the worker: {e}\n".encode())
            self._proc = None
        self._started_at = time.monotonic()

    def _watch(self) -> None:
        backoff = self.BACKOFF_MIN
        while not self._halt.wait(self.POLL_S):
            with self._lock:
                if self._halt.is_set():
                    return
                proc = self._proc
                code = None if proc is None else proc.poll()  # poll() reaps: no zombie
                if proc is not None and code is None:
                    if time.monotonic() - self._started_at >= self.STABLE_S:
                        backoff = self.BACKOFF_MIN
                    continue
                self.last_exit_code, self._proc = code, None
                self._close_log()
                delay, backoff = backoff, min(2 * backoff, self.BACKOFF_MAX)
            if self._halt.wait(delay):
                return
            with self._lock:
                if self._halt.is_set():
                    return
                self.restarts += 1
                self._spawn()

    def _close_log(self) -> None:
        if self._logf is not None:
            self._logf.close()
            self._logf = None


def _terminate(proc: subprocess.Popen, wait_s: float) -> int | None:
    if proc.poll() is None:
        proc.terminate()
        try:
            return proc.wait(wait_s)
        except subprocess.TimeoutExpired:
            proc.kill()
    return proc.wait()
