"""Start `codriver-server` as a separate process (the car side never imports the server), wait
until it says it is ready, and always stop it: on exit, on error, on Ctrl-C."""

from __future__ import annotations

import contextlib
import logging
import shutil
import signal
import socket
import subprocess
import sys
import threading
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

from shared import CodriverError

log = logging.getLogger(__name__)

READY_MARKER = "advisor ready"


class ServerProcessError(CodriverError, RuntimeError):
    """The advisor process did not start, or died; the message ends with its last output."""


def free_local_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (zenoh cannot report the port it
    picked for :0, so the caller picks one)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def free_local_endpoint() -> str:
    return f"tcp/127.0.0.1:{free_local_port()}"


def eval_prefix(backend: str) -> str:
    """The key prefix of an advisor an evaluation starts for itself (one per backend)."""
    return f"eval/{backend}"


def eval_advisor_args(backend: str, endpoint: str, flags: Sequence[str] = ()) -> list[str]:
    """codriver-server's arguments for such an advisor: `backend` listening on `endpoint`
    under eval_prefix(backend), no HTTP, warnings only, then `flags` (its model's)."""
    return [
        "--backend", backend, "--listen", endpoint, "--http", "off",
        "--prefix", eval_prefix(backend), "--server-id", f"eval-{backend}",
        "--log-level", "WARNING", *flags,
    ]  # fmt: skip


def server_command() -> list[str]:
    """The `codriver-server` next to this interpreter (a venv), else on PATH."""
    beside = Path(sys.executable).with_name("codriver-server")
    if beside.exists():
        return [str(beside)]
    found = shutil.which("codriver-server")
    if found is None:
        raise ServerProcessError("codriver-server is not installed (pip install -e .)")
    return [found]


class ServerProcess:
    """`with ServerProcess(["--backend", "vision", "--listen", ep, "--http", "off"]) as server:`"""

    def __init__(self, args: Sequence[str], *, ready_timeout_s: float = 60.0) -> None:
        self.args = list(args)
        self.ready_timeout_s = ready_timeout_s
        self._process: subprocess.Popen[str] | None = None
        self._ready = threading.Event()
        self._tail: deque[str] = deque(maxlen=30)
        self._reader: threading.Thread | None = None

    def start(self) -> ServerProcess:
        command = [*server_command(), *self.args]
        log.debug("starting %s", " ".join(command))
        self._process = subprocess.Popen(
            command,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            text=True,
            bufsize=1,
        )
        self._reader = threading.Thread(target=self._read_output, name="server-out", daemon=True)
        self._reader.start()
        if not self._ready.wait(self.ready_timeout_s) or self._process.poll() is not None:
            code = self._process.poll()
            self.stop()
            if code is not None:  # e.g. a flag it refused: argparse's own line comes last
                last = self._tail[-1] if self._tail else "no output"
                raise ServerProcessError(f"codriver-server exited at start (code {code}): {last}")
            raise ServerProcessError(
                f"codriver-server did not become ready within {self.ready_timeout_s:.0f} s: "
                + " | ".join(self._tail)
            )
        return self

    @property
    def pid(self) -> int:
        if self._process is None:
            raise ServerProcessError("not started")
        return self._process.pid

    def alive(self) -> bool:
        return self._process is not None and self._process.poll() is None

    def stop(self, timeout_s: float = 10.0) -> None:
        """SIGTERM, then SIGKILL if it does not exit in time."""
        process = self._process
        if process is None or process.poll() is not None:
            return
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            log.warning("codriver-server ignored SIGTERM for %.0f s; killing it", timeout_s)
            process.kill()
            process.wait(timeout_s)
        if self._reader is not None:
            self._reader.join(timeout_s)

    def __enter__(self) -> ServerProcess:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.stop()

    def _read_output(self) -> None:
        assert self._process is not None and self._process.stdout is not None
        for line in self._process.stdout:
            line = line.rstrip()
            self._tail.append(line)
            log.debug("server: %s", line)
            if READY_MARKER in line:
                self._ready.set()
        with contextlib.suppress(subprocess.TimeoutExpired):
            self._process.wait(5.0)  # its output ended: it exits, so `start` sees its code
        self._ready.set()
