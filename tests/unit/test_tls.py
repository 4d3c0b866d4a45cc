"""A self-signed pair for ``col serve --tls-cert --tls-key`` (``app/tls.py``), and the origins the
3D view may be framed from (``security.loopback_twins``, ``page_csp``)."""

from __future__ import annotations

import ipaddress
import ssl

import pytest
from cryptography import x509

from app.security import loopback_twins, page_csp, same_origin
from app.tls import self_signed


def test_a_self_signed_pair_loads_names_its_hosts_and_keeps_its_key_private(tmp_path):
    cert, key = self_signed(tmp_path / "tls")
    ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER).load_cert_chain(cert, key)  # what uvicorn does with them
    assert key.stat().st_mode & 0o077 == 0
    san = x509.load_pem_x509_certificate(cert.read_bytes()).extensions.get_extension_for_class(
        x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["localhost"]
    assert set(san.get_values_for_type(x509.IPAddress)) == {ipaddress.ip_address("127.0.0.1"),
                                                           ipaddress.ip_address("::1")}
    with pytest.raises(ValueError, match="exists already"):
        self_signed(tmp_path / "tls")
    named, _ = self_signed(tmp_path / "lan", ["col.lan", "192.168.1.20"])
    san = x509.load_pem_x509_certificate(named.read_bytes()).extensions.get_extension_for_class(
        x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["col.lan"]


def test_the_view_may_be_framed_from_the_loopback_twins_only():
    # an IPv6 address cannot be a CSP source (Chromium ignores it with a warning): never listed
    assert loopback_twins("https", "127.0.0.1:8443") == ["https://localhost:8443"]
    assert loopback_twins("http", "localhost:8000") == ["http://127.0.0.1:8000"]
    assert loopback_twins("https", "localhost") == ["https://127.0.0.1:443"]
    assert loopback_twins("http", "[::1]:8000") == ["http://127.0.0.1:8000", "http://localhost:8000"]
    assert loopback_twins("https", "col.lan:8443") == [] and loopback_twins("http", "") == []
    assert "frame-src 'self' https://localhost:8443;" in page_csp("<p>", ["https://localhost:8443"])


def test_the_origin_check_takes_the_https_origin():
    assert same_origin("https://127.0.0.1:8443", "127.0.0.1:8443")
    assert same_origin("https://col.lan", "col.lan:443") and same_origin("https://col.lan", "col.lan")
    assert not same_origin("https://evil.example", "127.0.0.1:8443")
