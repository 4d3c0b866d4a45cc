"""The server's settings (``Settings``), what ``col serve`` builds from its command line
(``app/serve.py``) and the tests pass to ``create_app``; a light module (no torch, no sim), so
that a command line is checked before the server's parts are imported."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from app import auth, security
from col_core.learn.history import DEFAULT_HISTORY

ROOT = Path(__file__).resolve().parent.parent


@dataclass
class Settings:
    db: str = ""
    """SQLAlchemy URL; empty = SQLite file ``<data_dir>/col.db``."""
    data_dir: Path = ROOT / "data"
    host: str = "127.0.0.1"
    allowed_hosts: tuple[str, ...] = ()
    """More names a Host header may carry (``col serve --allowed-host``, e.g. a reverse proxy's
    ``col.example.org``), as "name" (any port) or "name:port"; the bound ones, on the server's
    port, always may (``security.allowed_hosts``)."""
    viser_port: int = 8080
    """The 3D view's own port, on 127.0.0.1 only (moves up if taken); pages reach it at ``/view/``."""
    viewer: bool = True
    worker: bool = True
    new_run: bool = False
    run_name: str | None = None
    gusts: bool = True
    history: int = DEFAULT_HISTORY
    """Observation history k of the policies a new run trains and flies (``col_core.learn.history``);
    a resumed run keeps the k it was created with."""
    seed: int = 0
    mode: str = "demonstration"
    switching: str = "manual"
    budget: tuple[int, int, int] | None = None
    """Episodes of demonstration, intervention and evaluation before the budget switching function
    moves on (None: its defaults)."""
    pace: float = 1.0
    """Wall-clock speed-up of the sim (benchmarks only; 1 = real time)."""
    request_rate: float = 0.05
    """Requested interventions: the starting target share of agent steps with a request for help."""
    worker_args: tuple[str, ...] = ()
    """Extra command-line arguments of the training worker (``python -m app.worker --help``)."""
    auth: str = "auto"
    """Sign-in: "on" (tokens), "off" (one local trainer; loopback hosts only) or "auto" (on unless
    ``host`` is loopback); resolved to "on" or "off" at construction."""

    def __post_init__(self) -> None:
        self.auth = auth.resolve_mode(self.auth, self.host)
        self.allowed_hosts = tuple(self.allowed_hosts)
        self.host_rule()  # ValueError for a name that is not a host[:port], before anything starts

    def host_rule(self) -> security.HostRule:
        """The Host names this server answers to (``security.RequestGuard``)."""
        return security.allowed_hosts(self.host, self.allowed_hosts)

    def db_url(self) -> str:
        from app.store import default_url  # the store's module (SQLAlchemy) only when asked

        return self.db or default_url(self.data_dir)
