"""A self-signed certificate for ``col serve --tls-cert F --tls-key F`` (``col tls-selfsigned DIR``).

Why TLS at all: a remote trainer's browser gives the Gamepad API to secure contexts only (https,
or loopback), so over plain http a remote trainer cannot use a gamepad. A self-signed pair is for
a LAN or a test; browsers warn once about it. A public name should get a real certificate.

Needs the ``cryptography`` package (the ``tls`` extra); ``openssl`` makes the same pair
(README, "Serving over TLS").
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from collections.abc import Sequence
from pathlib import Path

DEFAULT_NAMES = ("localhost", "127.0.0.1", "::1")
CERT_FILE, KEY_FILE = "cert.pem", "key.pem"


def self_signed(directory: Path | str, names: Sequence[str] = DEFAULT_NAMES, days: int = 365) -> tuple[Path, Path]:
    """Write ``cert.pem`` and ``key.pem`` (EC P-256, the key readable by its owner only) into
    ``directory`` for ``names`` (DNS names and IP addresses, the first one also the subject);
    returns their paths. Refuses to overwrite an existing pair."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    if not names or days < 1:
        raise ValueError("at least one name and days >= 1 required")
    directory = Path(directory)
    cert_path, key_path = directory / CERT_FILE, directory / KEY_FILE
    if cert_path.exists() or key_path.exists():
        raise ValueError(f"{cert_path} or {key_path} exists already; remove them or choose another directory")
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, names[0])])
    now = dt.datetime.now(dt.UTC)
    cert = (
        x509.CertificateBuilder().subject_name(subject).issuer_name(subject).public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.SubjectAlternativeName([_san(n) for n in names]), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
        .sign(key, hashes.SHA256())
    )  # fmt: skip
    directory.mkdir(parents=True, exist_ok=True)
    fd = os.open(key_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                  serialization.NoEncryption()))  # fmt: skip
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return cert_path, key_path


def _san(name: str):
    from cryptography import x509

    try:
        return x509.IPAddress(ipaddress.ip_address(name.strip("[]")))
    except ValueError:
        return x509.DNSName(name)
