"""Sign-in's pure parts: the failed sign-in limiter's sliding window, the redaction of tokens from
uvicorn's log lines, and the refusal of auth off on a non-loopback host (before anything starts)."""

from __future__ import annotations

import logging

import pytest

from app import auth
from app.auth import FailureLimiter, RedactTokens
from app.cli import main
from app.main import Settings


def test_the_limiter_window_slides_and_addresses_are_separate():
    lim = FailureLimiter(limit=3, window_s=60.0, max_clients=2)
    for t in (0.0, 10.0, 20.0):
        assert lim.retry_after("a", t) == 0
        lim.fail("a", t)
    assert lim.retry_after("a", 30.0) == pytest.approx(30.0) and lim.retry_after("b", 30.0) == 0
    assert lim.retry_after("a", 60.5) == 0  # the first failure left the window
    lim.fail("b", 61.0)
    lim.fail("c", 62.0)  # over max_clients: the client whose last failure is oldest is forgotten
    assert set(lim.tracked()) == {"b", "c"}


def test_uvicorn_log_lines_lose_the_query_token():
    record = logging.LogRecord("uvicorn.error", logging.INFO, __file__, 1, '%s - "WebSocket %s" %s',
                               (("1.2.3.4", 5), "/ws/control?token=s3cret&x=1", "403"), None)  # fmt: skip
    assert RedactTokens().filter(record)
    assert record.getMessage() == "('1.2.3.4', 5) - \"WebSocket /ws/control?token=[redacted]&x=1\" 403"
    auth.install_log_redaction()
    auth.install_log_redaction()
    assert sum(isinstance(f, RedactTokens) for f in logging.getLogger("uvicorn.error").filters) == 1


def test_auth_off_is_refused_on_a_non_loopback_host(capsys):
    with pytest.raises(ValueError, match="loopback"):
        Settings(host="0.0.0.0", auth="off")
    with pytest.raises(SystemExit) as exc:
        main(["serve", "--host", "0.0.0.0", "--auth", "off", "--no-viewer", "--no-worker"])
    assert exc.value.code == 2 and "only allowed on a loopback host" in capsys.readouterr().err
    assert Settings(host="0.0.0.0").auth == "on" and Settings(host="192.168.1.5", auth="auto").auth == "on"
    assert Settings().auth == "off" and Settings(host="localhost").auth == "off" and Settings(host="::1").auth == "off"
    assert Settings(auth="on").auth == "on"
    with pytest.raises(ValueError):
        Settings(auth="maybe")
    assert [auth.is_loopback(h) for h in ("127.0.0.1", "127.1.2.3", "[::1]", "LOCALHOST", "0.0.0.0", "::", "col")] == [
        True, True, True, True, False, False, False]  # fmt: skip
