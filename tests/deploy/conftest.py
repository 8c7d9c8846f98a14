"""Fixtures for the deployment tests: certificates made by the shipped script, once per run."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from shared import TlsFiles

REPO = Path(__file__).resolve().parents[2]
DEPLOY = REPO / "deploy"
MAKE_CERTS = DEPLOY / "make-certs.sh"
# Every identity the tests use; `intruder` has a valid certificate but no access rules.
NAMES = ("router", "advisor", "operator", "car-01", "car-02", "intruder")


def make_certs(directory: Path, *names: str) -> subprocess.CompletedProcess[str]:
    """Run deploy/make-certs.sh as docs/deploy.md does, for loopback names."""
    return subprocess.run(
        [
            "bash",
            str(MAKE_CERTS),
            "-d",
            str(directory),
            "-s",
            "localhost",
            "-s",
            "127.0.0.1",
            *names,
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


@pytest.fixture(scope="session")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A private CA and one certificate per name in NAMES."""
    if shutil.which("openssl") is None:
        pytest.skip("the openssl command is needed to make certificates")
    directory = tmp_path_factory.mktemp("certs")
    result = make_certs(directory, *NAMES)
    assert result.returncode == 0, result.stderr
    return directory


@pytest.fixture(scope="session")
def other_ca(tmp_path_factory: pytest.TempPathFactory, certs: Path) -> Path:
    """A second, unrelated CA with certificates of the same names: valid-looking, not ours."""
    directory = tmp_path_factory.mktemp("other-ca")
    result = make_certs(directory, "car-01", "advisor")
    assert result.returncode == 0, result.stderr
    return directory


def tls_of(directory: Path, name: str, *, mutual: bool = True) -> TlsFiles:
    return TlsFiles(
        directory / "ca.pem", directory / f"{name}.pem", directory / f"{name}.key", mutual=mutual
    )
