# Shared pytest configuration for col's tests. Run the suite as `python -m pytest` from the
# repository root, which puts the root on sys.path so that `col_core` imports uninstalled.
"""Fixtures shared by the test files.

``store_url``: a URL of an empty store database, once on SQLite (a file in the test's tmp folder,
in a folder that does not exist yet) and once on PostgreSQL (a fresh database per test; see
``tests/pg.py`` for where the server comes from). Without any PostgreSQL server the PostgreSQL
cases fail with what to do; ``-m "not postgresql"`` deselects them explicitly (never a silent skip).
"""

from __future__ import annotations

import pytest

from tests import pg

BACKENDS = [
    pytest.param("sqlite", id="sqlite"),
    pytest.param("postgresql", id="postgresql", marks=pytest.mark.postgresql),
]


def pytest_configure(config):
    config.addinivalue_line("markers", "postgresql: needs a PostgreSQL server (tests/pg.py; -m 'not postgresql' deselects)")


@pytest.fixture(scope="session")
def pg_server():
    """The PostgreSQL server of this session (started on first use, stopped at the end)."""
    try:
        server = pg.PgServer.from_environment()
    except pg.PgUnavailable as e:
        reason = str(e)
    else:
        yield server
        server.close()
        return
    pytest.fail(reason, pytrace=False)  # not a skip: PostgreSQL is part of the default suite


@pytest.fixture
def pg_url(pg_server):
    """A fresh, empty PostgreSQL database for one test."""
    with pg_server.database() as url:
        yield url


@pytest.fixture
def sqlite_url(tmp_path):
    return f"sqlite:///{tmp_path / 'db' / 'col.db'}"  # the "db" folder does not exist yet


@pytest.fixture(params=BACKENDS)
def store_url(request):
    """An empty store database on each backend (SQLite file, PostgreSQL database)."""
    return request.getfixturevalue("sqlite_url" if request.param == "sqlite" else "pg_url")
