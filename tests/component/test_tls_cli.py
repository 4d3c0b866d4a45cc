"""``col tls-selfsigned`` and ``col serve --tls-cert/--tls-key``'s checks (the TLS server itself:
tests/e2e/test_browser_view.py)."""

from __future__ import annotations

import ssl

import pytest

from app.cli import main


def test_tls_selfsigned_writes_a_pair_and_says_how_to_serve_it(tmp_path, capsys):
    assert main(["tls-selfsigned", str(tmp_path / "tls"), "--name", "col.lan", "--days", "30"]) == 0
    cert, key = tmp_path / "tls" / "cert.pem", tmp_path / "tls" / "key.pem"
    ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER).load_cert_chain(cert, key)
    assert f"col serve --tls-cert {cert} --tls-key {key}" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:  # an existing pair is never overwritten
        main(["tls-selfsigned", str(tmp_path / "tls")])
    assert exc.value.code == 2 and "exists already" in capsys.readouterr().err


@pytest.mark.parametrize("argv, says", [
    (["--tls-cert", "{cert}"], "go together"),
    (["--tls-key", "{key}"], "go together"),
    (["--tls-cert", "{cert}", "--tls-key", "{missing}"], "--tls-key: no file"),
])  # fmt: skip
def test_serve_refuses_half_a_tls_pair_or_a_missing_file(tmp_path, capsys, argv, says):
    main(["tls-selfsigned", str(tmp_path)])
    capsys.readouterr()
    files = {"cert": tmp_path / "cert.pem", "key": tmp_path / "key.pem", "missing": tmp_path / "nope.pem"}
    with pytest.raises(SystemExit) as exc:
        main(["serve", "--no-viewer", "--no-worker", *(a.format(**files) for a in argv)])
    assert exc.value.code == 2 and says in capsys.readouterr().err
