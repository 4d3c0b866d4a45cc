"""A real ``col serve`` in a subprocess: used by the end-to-end and fault tests and by the benchmarks."""

from __future__ import annotations

import json
import socket
import ssl
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path


def poll_until(pred, timeout: float, what: str, every: float = 0.02):
    """``pred()``'s first true value, polled every ``every`` s; ``TimeoutError`` naming ``what``
    after ``timeout`` s (the benches' waits on a server or a page)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if v := pred():
            return v
        time.sleep(every)
    raise TimeoutError(f"timed out waiting for {what}")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    def __init__(self, data_dir: Path, *args: str, port: int | None = None, viser_port: int | None = None,
                 token: str | None = None, tls: tuple[Path, Path] | None = None):
        self.data_dir = Path(data_dir)
        self.token = token
        self.tls = tls
        """``(cert, key)``: serve https / wss with them (``col serve --tls-cert --tls-key``); get and
        post then trust that certificate only."""
        self._ssl = ssl.create_default_context(cafile=str(tls[0])) if tls else None
        """Sent as ``Authorization: Bearer`` by get/post (for a server with auth on)."""
        self.port = port or free_port()
        self.viser_port = viser_port or free_port()
        self.args = args
        self.proc: subprocess.Popen | None = None
        self.log = self.data_dir / f"server-{self.port}.log"

    @property
    def url(self) -> str:
        return f"{'https' if self.tls else 'http'}://127.0.0.1:{self.port}"

    @property
    def db(self) -> str:
        return f"sqlite:///{self.data_dir / 'col.db'}"

    def start(self, timeout: float = 60.0) -> Server:
        self.data_dir.mkdir(parents=True, exist_ok=True)
        cmd = [sys.executable, "-m", "app", "serve", "--port", str(self.port), "--viser-port",
               str(self.viser_port), "--data-dir", str(self.data_dir), *self.args]
        if self.tls:
            cmd += ["--tls-cert", str(self.tls[0]), "--tls-key", str(self.tls[1])]
        self._logf = open(self.log, "ab")
        self.proc = subprocess.Popen(cmd, stdout=self._logf, stderr=subprocess.STDOUT,
                                     env={**__import__("os").environ, "OMP_NUM_THREADS": "1"})
        deadline = time.time() + timeout
        while time.time() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited {self.proc.returncode}: {self.log.read_text()[-3000:]}")
            try:
                self.get("/api/state")
                return self
            except urllib.error.HTTPError as e:
                if e.code == 401:  # auth on and no token: it is up
                    return self
                time.sleep(0.2)
            except OSError:
                time.sleep(0.2)
        raise RuntimeError(f"server did not come up: {self.log.read_text()[-3000:]}")

    def _headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"} if self.token else {}

    def get(self, path: str):
        req = urllib.request.Request(self.url + path, headers=self._headers())
        with urllib.request.urlopen(req, timeout=5, context=self._ssl) as r:
            return json.loads(r.read())

    def post(self, path: str, body: dict | None = None):
        data = json.dumps(body).encode() if body is not None else b""
        req = urllib.request.Request(self.url + path, data=data, method="POST",
                                     headers={"Content-Type": "application/json", **self._headers()})
        with urllib.request.urlopen(req, timeout=5, context=self._ssl) as r:
            return json.loads(r.read())

    def wait(self, pred, timeout: float = 10.0, path: str = "/api/state"):
        deadline = time.time() + timeout
        last = None
        while time.time() < deadline:
            last = self.get(path)
            if pred(last):
                return last
            time.sleep(0.1)
        raise AssertionError(f"timed out; last {path}: {last}")

    def kill(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        if getattr(self, "_logf", None):
            self._logf.close()
