"""PostgreSQL for the tests: a given server (``COL_TEST_PG_URL``) or a throwaway cluster.

``PgServer.from_environment()`` decides, in this order:

1. ``COL_TEST_PG_URL=postgresql+psycopg://user:pw@host:port/db``: that server is used. If its user
   may create databases, every test gets a database of its own (``col_test_<pid>_<n>``, dropped
   afterwards); otherwise every test starts from an emptied ``db`` (all its tables dropped).
2. PostgreSQL's server programs on this machine (Debian's ``/usr/lib/postgresql/<version>/bin``,
   the newest version, else ``initdb`` on PATH): a cluster is created in a temporary folder,
   listening on 127.0.0.1 and a free port only, started with ``pg_ctl`` and removed at the end.
   As root the cluster runs as the ``postgres`` user (PostgreSQL refuses to run as root).
   Durability is off there (``fsync=off``): the tests kill clients, never the server. A cluster
   left behind by a session that was killed is stopped and removed by the next one.
3. Nothing: ``PgUnavailable`` with what to do; the fixtures turn it into a failure, never a skip.

``python tests/pg.py [--fast]`` starts such a cluster by hand, prints its URL and removes it on
Ctrl-C (durable unless ``--fast``), e.g. for ``COL_TEST_PG_URL`` or a measurement.
"""

from __future__ import annotations

import contextlib
import glob
import itertools
import os
import pwd
import re
import shlex
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from sqlalchemy import MetaData, create_engine, text
from sqlalchemy.engine import URL, make_url
from sqlalchemy.pool import NullPool

ENV_URL = "COL_TEST_PG_URL"
PREFIX = "col-pg-"  # temporary folders of the clusters: col-pg-<pid of the process that made it>-<random>
HOW_TO = (
    f"set {ENV_URL}=postgresql+psycopg://user:password@host:port/db (a user that may CREATE DATABASE), "
    "or install PostgreSQL's server programs (Debian: apt-get install postgresql; .ci/run does) so that "
    "the tests start a throwaway cluster; or leave the PostgreSQL cases out explicitly with -m 'not postgresql'"
)


class PgUnavailable(RuntimeError):
    """No PostgreSQL server could be found or started."""


def find_bindir() -> Path | None:
    """The folder of ``initdb``/``pg_ctl``: Debian's newest ``/usr/lib/postgresql/*/bin``, else PATH."""

    def version(p: str) -> tuple[int, ...]:
        return tuple(int(x) for x in re.findall(r"\d+", Path(p).parent.parent.name)) or (0,)

    debian = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=version)
    if debian:
        return Path(debian[-1]).parent
    on_path = shutil.which("initdb")
    if on_path and shutil.which("pg_ctl", path=str(Path(on_path).parent)):
        return Path(on_path).parent
    return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _admin_engine(url: str | URL):
    return create_engine(url, isolation_level="AUTOCOMMIT", poolclass=NullPool)


class Cluster:
    """A throwaway PostgreSQL cluster in a temporary folder (``start`` / ``stop``)."""

    def __init__(self, bindir: Path, *, durable: bool = False):
        self.bindir, self.durable = bindir, durable
        self.dir: Path | None = None
        self.port = 0
        self.user = None  # the OS user that runs the server; None: this process's user
        if os.geteuid() == 0:
            try:
                self.user = pwd.getpwnam("postgres")
            except KeyError:
                raise PgUnavailable(
                    "running as root, PostgreSQL needs an unprivileged user to run as, and there is no "
                    f"'postgres' user (Debian's postgresql package creates it); {HOW_TO}"
                ) from None

    @property
    def url(self) -> URL:
        return URL.create("postgresql+psycopg", username="postgres", host="127.0.0.1", port=self.port,
                          database="postgres")  # fmt: skip

    def _run(self, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
        cmd = [str(self.bindir / args[0]), *args[1:]]
        if self.user is not None:
            runuser = shutil.which("runuser")
            if runuser:
                cmd = [runuser, "-u", self.user.pw_name, "--", *cmd]
            else:
                cmd = ["su", self.user.pw_name, "-s", "/bin/sh", "-c", shlex.join(cmd)]
        return subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=timeout, cwd=self.dir)

    def start(self) -> Cluster:
        self._reap_stale()
        # Not under pytest's tmp folder: that one is private to this user (the server runs as
        # postgres when we are root), and the socket path must stay short.
        self.dir = Path(tempfile.mkdtemp(prefix=f"{PREFIX}{os.getpid()}-"))
        if self.user is not None:
            os.chown(self.dir, self.user.pw_uid, self.user.pw_gid)
        data, log = self.dir / "data", self.dir / "server.log"
        r = self._run("initdb", "-D", str(data), "-U", "postgres", "-A", "trust", "-E", "UTF8",
                      "--locale=C", "--no-sync", "--no-instructions")  # fmt: skip
        if r.returncode != 0:
            self.stop()
            raise PgUnavailable(f"initdb failed ({r.returncode}): {r.stderr.strip() or r.stdout.strip()}")
        settings = ["-c listen_addresses=127.0.0.1", f"-k {self.dir}", "-c max_connections=100"]
        if not self.durable:
            settings += ["-c fsync=off", "-c synchronous_commit=off", "-c full_page_writes=off"]
        for attempt in itertools.count():
            self.port = _free_port()
            r = self._run("pg_ctl", "-D", str(data), "-l", str(log), "-w", "-t", "60",
                          "-o", " ".join([f"-p {self.port}", *settings]), "start")  # fmt: skip
            if r.returncode == 0:
                return self
            if attempt == 2:  # the port may have been taken between the probe and the start
                tail = log.read_text(errors="replace")[-2000:] if log.exists() else ""
                self.stop()
                raise PgUnavailable(f"pg_ctl start failed ({r.returncode}): {r.stderr.strip()}\n{tail}")

    def stop(self) -> None:
        if self.dir is None:
            return
        if (self.dir / "data" / "postmaster.pid").exists():
            self._run("pg_ctl", "-D", str(self.dir / "data"), "-m", "immediate", "-w", "-t", "30", "stop")
        shutil.rmtree(self.dir, ignore_errors=True)
        self.dir = None

    def _reap_stale(self) -> None:
        """Stop and remove the clusters of earlier sessions that died without stopping theirs."""
        for d in glob.glob(os.path.join(tempfile.gettempdir(), f"{PREFIX}*-*")):
            m = re.fullmatch(rf"{PREFIX}(\d+)-.*", os.path.basename(d))
            if m is None or _alive(int(m.group(1))):
                continue
            self.dir = Path(d)
            self.stop()


class PgServer:
    """Where the PostgreSQL tests' databases come from; ``database()`` gives one per test."""

    def __init__(self, url: str | URL, cluster: Cluster | None = None):
        self.url = make_url(url)
        self.cluster = cluster
        self._n = itertools.count()
        with _admin_engine(self.url).connect() as conn:
            self.version = conn.exec_driver_sql("SHOW server_version").scalar()
            self.can_create = bool(conn.exec_driver_sql(
                "SELECT rolcreatedb OR rolsuper FROM pg_roles WHERE rolname = current_user").scalar())  # fmt: skip

    @classmethod
    def from_environment(cls) -> PgServer:
        given = os.environ.get(ENV_URL, "").strip()
        if given:
            if make_url(given).get_backend_name() != "postgresql":
                raise PgUnavailable(f"{ENV_URL} must be a postgresql URL, got {given!r}")
            try:
                return cls(given)
            except Exception as e:  # any failure to connect: reported with what to do
                raise PgUnavailable(f"cannot connect to {ENV_URL}: {e}") from e
        bindir = find_bindir()
        if bindir is None:
            raise PgUnavailable(f"no PostgreSQL server for the PostgreSQL tests: {HOW_TO}")
        cluster = Cluster(bindir).start()
        try:
            return cls(cluster.url, cluster)
        except Exception:
            cluster.stop()
            raise

    def close(self) -> None:
        if self.cluster is not None:
            self.cluster.stop()

    @contextlib.contextmanager
    def database(self) -> Iterator[str]:
        """The URL (password included) of an empty database, for the time of the ``with``."""
        if not self.can_create:
            self._empty(self.url)
            yield self.url.render_as_string(hide_password=False)
            return
        name = f"col_test_{os.getpid()}_{next(self._n)}"
        admin = _admin_engine(self.url)
        with admin.connect() as conn:
            conn.exec_driver_sql(f'CREATE DATABASE "{name}"')
        try:
            yield self.url.set(database=name).render_as_string(hide_password=False)
        finally:
            with admin.connect() as conn:  # FORCE: also when a test left connections open
                conn.exec_driver_sql(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
            admin.dispose()

    @staticmethod
    def _empty(url: URL) -> None:
        """Drop every table (alembic_version included) and enum type of the database's schema."""
        engine = _admin_engine(url)
        with engine.connect() as conn:
            md = MetaData()
            md.reflect(conn)
            md.drop_all(conn)
            enums = conn.execute(text(
                "SELECT t.typname FROM pg_type t JOIN pg_namespace n ON n.oid = t.typnamespace "
                "WHERE t.typtype = 'e' AND n.nspname = current_schema()")).scalars().all()  # fmt: skip
            for name in enums:
                conn.exec_driver_sql(f'DROP TYPE IF EXISTS "{name}" CASCADE')
        engine.dispose()


def main() -> None:
    """Start a cluster, print its URL, and stop it on Ctrl-C or SIGTERM."""
    import argparse
    import signal
    import sys

    p = argparse.ArgumentParser(description="Start a throwaway PostgreSQL cluster and print its URL.")
    p.add_argument("--fast", action="store_true", help="fsync=off, synchronous_commit=off (as in the tests)")
    a = p.parse_args()
    bindir = find_bindir()
    if bindir is None:
        sys.exit(f"no PostgreSQL server programs found: {HOW_TO}")
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    cluster = Cluster(bindir, durable=not a.fast).start()
    try:
        print(cluster.url.render_as_string(hide_password=False), flush=True)
        with contextlib.suppress(KeyboardInterrupt):
            while True:
                time.sleep(3600)
    finally:
        cluster.stop()


if __name__ == "__main__":
    main()
