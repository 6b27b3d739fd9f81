"""Certificates for tests and benchmarks, made with the openssl command: a CA, and certificates it signs for given
addresses. Not for production: 2-day validity, keys without passphrases."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path


def have_openssl() -> bool:
    return shutil.which("openssl") is not None


def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, capture_output=True)


def make_ca(out: Path, name: str = "ca") -> tuple[Path, Path]:
    """A self-signed CA: (certificate, key)."""
    cert, key = out / f"{name}.pem", out / f"{name}.key"
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", f"/CN=tadpo test {name}",
             "-keyout", str(key), "-out", str(cert))
    return cert, key


def make_cert(out: Path, ca: tuple[Path, Path], name: str, ips: tuple[str, ...] = ("127.0.0.1",),
              dns: tuple[str, ...] = ()) -> tuple[Path, Path]:
    """A certificate for ``ips`` and ``dns`` names (subjectAltName: peers verify the address they reach) signed by
    ``ca``."""
    cert, key, csr = out / f"{name}.pem", out / f"{name}.key", out / f"{name}.csr"
    ext = out / f"{name}.ext"
    ext.write_text("subjectAltName=" + ",".join([f"IP:{ip}" for ip in ips] + [f"DNS:{d}" for d in dns]) + "\n")
    _openssl("req", "-newkey", "rsa:2048", "-nodes", "-subj", f"/CN={name}", "-keyout", str(key), "-out", str(csr))
    _openssl("x509", "-req", "-in", str(csr), "-CA", str(ca[0]), "-CAkey", str(ca[1]), "-CAcreateserial", "-days",
             "2", "-extfile", str(ext), "-out", str(cert))
    return cert, key
