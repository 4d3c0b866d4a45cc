# Shared pytest configuration for col's tests. Run the suite as `python -m pytest` from the
# repository root, which puts the root on sys.path so that `col_core` imports uninstalled.
"""Fixtures shared by the test files, and the tiers.

Every test lives in one tier folder and gets that tier's marker here (``-m unit``, ``-m component``,
``-m e2e`` select a folder): ``unit/`` pure functions and small objects, ``component/`` one real
part in-process, ``e2e/`` a real server process, the browser, faults. A test file outside them is
a collection error.

``store_url``: a URL of an empty store database, once on SQLite (a file in the test's tmp folder,
in a folder that does not exist yet) and once on PostgreSQL (a fresh database per test; see
``tests/pg.py`` for where the server comes from). Without any PostgreSQL server the PostgreSQL
cases fail with what to do; ``-m "not postgresql"`` deselects them explicitly (never a silent skip).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests import pg

TESTS = Path(__file__).resolve().parent
TIERS = ("unit", "component", "e2e")

BACKENDS = [
    pytest.param("sqlite", id="sqlite"),
    pytest.param("postgresql", id="postgresql", marks=pytest.mark.postgresql),
]


def pytest_configure(config):
    config.addinivalue_line("markers", "postgresql: needs a PostgreSQL server (tests/pg.py; -m 'not postgresql' deselects)")


@pytest.hookimpl(tryfirst=True)  # before -m deselects by marker
def pytest_collection_modifyitems(config, items):
    """Mark every test with the tier of its folder (tests/<tier>/...)."""
    outside = set()
    for item in items:
        try:
            tier = Path(item.path).resolve().relative_to(TESTS).parts[0]
        except ValueError:  # not under tests/
            continue
        if tier in TIERS:
            item.add_marker(getattr(pytest.mark, tier))
        else:
            outside.add(str(Path(item.path).relative_to(TESTS.parent)))
    if outside:
        raise pytest.UsageError(f"tests outside the tier folders tests/{{{','.join(TIERS)}}}/: {sorted(outside)}")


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
