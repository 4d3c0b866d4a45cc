"""The database engine of a store: SQLite's pragmas and ``BEGIN IMMEDIATE`` writes, PostgreSQL's
pool, the default SQLite file, and the Alembic configuration of the migrations."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from alembic.config import Config
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.pool import StaticPool



BUSY_TIMEOUT_MS = 5000
_MIGRATIONS = Path(__file__).resolve().parent / "migrations"
MIGRATION_LOCK_KEY = 0x636F6C5F6D6967
"""PostgreSQL advisory lock held while migrating (two servers opening one new database)."""


# ----------------------------------------------------------------------------- engine


def _sqlite_on_connect(dbapi_connection, _record) -> None:
    # Let SQLAlchemy emit BEGIN itself (see _sqlite_on_begin): the sqlite3 module would otherwise
    # begin lazily at the first write, so a read followed by a write could fail with "locked".
    dbapi_connection.isolation_level = None
    cur = dbapi_connection.cursor()
    cur.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
    cur.execute("PRAGMA journal_mode = WAL")
    cur.execute("PRAGMA synchronous = NORMAL")
    cur.execute("PRAGMA foreign_keys = ON")
    cur.close()


def _sqlite_on_begin(conn) -> None:
    conn.exec_driver_sql(f"BEGIN {conn.get_execution_options().get('sqlite_begin', '')}")


def _make_engine(url: str) -> tuple[Engine, Engine]:
    """The engine for reads and a copy of it (same pool) whose transactions are writes."""
    u = make_url(url)
    if u.get_backend_name() != "sqlite":
        engine = create_engine(url, pool_pre_ping=True)
        return engine, engine
    memory = u.database in (None, "", ":memory:") or u.query.get("mode") == "memory"
    kw: dict[str, Any] = {"connect_args": {"check_same_thread": False}}
    if memory:
        kw["poolclass"] = StaticPool  # one connection, so every thread sees the same database
    else:
        Path(u.database).parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(url, **kw)
    event.listen(engine, "connect", _sqlite_on_connect)
    event.listen(engine, "begin", _sqlite_on_begin)
    return engine, engine.execution_options(sqlite_begin="IMMEDIATE")


def default_url(data_dir: str | Path) -> str:
    """The SQLite file ``<data_dir>/col.db`` that ``col serve`` and ``col users`` use by default."""
    return f"sqlite:///{(Path(data_dir) / 'col.db').as_posix()}"


def alembic_config(connection=None) -> Config:
    """Alembic configuration of the store's migrations, built in code (no alembic.ini)."""
    cfg = Config()
    cfg.set_main_option("script_location", str(_MIGRATIONS).replace("%", "%%"))
    cfg.attributes["connection"] = connection
    return cfg
