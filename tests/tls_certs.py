"""Throw-away TLS certificates for tests, made at run time with Debian's ``openssl``.

One CA and, per name, an EC P-256 certificate with CN = name and the given IP addresses (and
the name) as subject alternative names; X.509 v3 and no extended key usage, so one
certificate serves a router both to listen and to connect (mutual TLS).
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path

import pytest


def need_openssl() -> str:
    """The ``openssl`` program, or skip the test saying why."""
    path = shutil.which("openssl")
    if path is None:
        pytest.skip("openssl is not installed (Debian package openssl) to make test certificates")
    return path


def _run(*args: str) -> None:
    subprocess.run(args, check=True, capture_output=True, timeout=30)


def make_certificates(folder: Path, names: Mapping[str, Sequence[str]]) -> dict[str, Path]:
    """``ca.pem`` and ``<name>.pem`` / ``<name>.key`` for each name → its IP addresses.

    Returns ``{"ca": ca.pem, name: name.pem, ...}`` (each key beside its certificate)."""
    openssl = need_openssl()
    folder.mkdir(parents=True, exist_ok=True)
    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes")
    ca, ca_key = folder / "ca.pem", folder / "ca.key"
    _run(openssl, "req", "-x509", *ec, "-keyout", str(ca_key), "-out", str(ca),
         "-days", "2", "-subj", "/CN=objectgrabber-test-ca")  # fmt: skip
    out = {"ca": ca}
    for name, addresses in names.items():
        cert, key, csr = folder / f"{name}.pem", folder / f"{name}.key", folder / f"{name}.csr"
        ext = folder / f"{name}.ext"
        san = ",".join([*(f"IP:{a}" for a in addresses), f"DNS:{name}"])
        ext.write_text(f"subjectAltName={san}\n")
        _run(openssl, "req", *ec, "-keyout", str(key), "-out", str(csr), "-subj", f"/CN={name}")
        _run(openssl, "x509", "-req", "-in", str(csr), "-CA", str(ca), "-CAkey", str(ca_key),
             "-CAcreateserial", "-out", str(cert), "-days", "2", "-extfile", str(ext))  # fmt: skip
        out[name] = cert
    return out
