"""deploy/make-certs.sh: one private CA, per-identity certificates that rustls (zenoh) accepts."""

from __future__ import annotations

import stat
import subprocess
from pathlib import Path

from tests.deploy.conftest import make_certs


def _openssl_text(pem: Path) -> str:
    return subprocess.run(
        ["openssl", "x509", "-in", str(pem), "-noout", "-text"],
        capture_output=True, text=True, check=True, timeout=10,
    ).stdout  # fmt: skip


def test_each_name_gets_a_certificate_signed_by_the_ca(certs: Path) -> None:
    for name in ("car-01", "advisor"):
        verify = subprocess.run(
            ["openssl", "verify", "-CAfile", str(certs / "ca.pem"), str(certs / f"{name}.pem")],
            capture_output=True, text=True, timeout=10, check=False,
        )  # fmt: skip
        assert verify.returncode == 0, verify.stderr
        text = _openssl_text(certs / f"{name}.pem")
        assert f"CN = {name}" in text  # what the access-control rules match
        assert f"DNS:{name}, DNS:localhost, IP Address:127.0.0.1" in text
        assert "TLS Web Server Authentication, TLS Web Client Authentication" in text


def test_private_keys_are_owner_only(certs: Path) -> None:
    for key in ("ca.key", "car-01.key"):
        assert stat.S_IMODE((certs / key).stat().st_mode) == 0o600


def test_the_ca_is_kept_when_a_car_is_added(tmp_path: Path) -> None:
    assert make_certs(tmp_path, "car-01").returncode == 0
    ca_before = (tmp_path / "ca.pem").read_bytes()
    assert make_certs(tmp_path, "car-09").returncode == 0
    assert (tmp_path / "ca.pem").read_bytes() == ca_before
    assert "CN = car-09" in _openssl_text(tmp_path / "car-09.pem")


def test_names_that_are_not_ids_are_refused(tmp_path: Path) -> None:
    result = make_certs(tmp_path / "certs", "car-01", "../evil")
    assert result.returncode == 2
    assert "must be 1-64 characters" in result.stderr
    assert not (tmp_path / "certs").exists()
