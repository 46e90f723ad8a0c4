"""The MQTT broker: ``--broker HOST:PORT`` names one, ``--broker local`` starts Mosquitto as a child process.

:class:`LocalBroker` runs the Debian package's ``mosquitto`` binary (never the system service) with a
generated configuration: one listener on 127.0.0.1 at a free port, anonymous clients, no persistence,
``set_tcp_nodelay`` (Nagle off: latency over batching, what a fleet's state topics want).
It waits (bounded: ``start_timeout``) until the port accepts connections and terminates the child on exit.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError

LOOPBACK = "127.0.0.1"
MOSQUITTO_PATHS = ("/usr/sbin/mosquitto", "/usr/bin/mosquitto")


@dataclass(frozen=True)
class BrokerAddress:
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.host}:{self.port}"


def parse_broker(text: str) -> BrokerAddress | None:
    """``HOST:PORT`` -> BrokerAddress; ``local`` -> None (start one); InputError naming ``--broker`` otherwise."""
    if text == "local":
        return None
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"--broker must be HOST:PORT or local, got {text!r}")
    return BrokerAddress(host, int(port))


def mosquitto_binary() -> str | None:
    """The mosquitto executable, or None when the Debian package is not installed."""
    found = shutil.which("mosquitto")
    if found:
        return found
    return next((p for p in MOSQUITTO_PATHS if os.access(p, os.X_OK)), None)


def free_port(host: str = LOOPBACK) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def port_open(address: BrokerAddress, timeout: float = 0.2) -> bool:
    try:
        with socket.create_connection((address.host, address.port), timeout=timeout):
            return True
    except OSError:
        return False


class LocalBroker:
    """A Mosquitto child process on 127.0.0.1 (``with LocalBroker() as b: b.address``)."""

    def __init__(self, port: int | None = None, start_timeout: float = 10.0):
        self._port = port
        self.start_timeout = start_timeout
        self.process: subprocess.Popen | None = None
        self.address: BrokerAddress | None = None
        self._dir: tempfile.TemporaryDirectory | None = None

    def start(self) -> BrokerAddress:
        binary = mosquitto_binary()
        if binary is None:
            raise InputError(
                "--broker local: the mosquitto broker is not installed (Debian package mosquitto; "
                "scripts/setup.sh installs it)"
            )
        self._dir = tempfile.TemporaryDirectory(prefix="tirl_mosquitto_")
        conf = Path(self._dir.name) / "mosquitto.conf"
        for _attempt in range(3):  # a port taken between the probe and the bind: try another (bounded)
            port = self._port or free_port()
            conf.write_text(
                f"listener {port} {LOOPBACK}\nallow_anonymous true\npersistence false\n"
                # no Nagle towards the subscribers (its default is on): each state goes out when published
                "set_tcp_nodelay true\nmax_queued_messages 100000\nlog_type error\nlog_type warning\n",
                encoding="utf-8",
            )
            log = open(Path(self._dir.name) / "mosquitto.log", "wb")  # noqa: SIM115 (closed in stop)
            self._log = log
            self.process = subprocess.Popen(
                [binary, "-c", str(conf)], stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
            )
            address = BrokerAddress(LOOPBACK, port)
            deadline = time.monotonic() + self.start_timeout
            while time.monotonic() < deadline and self.process.poll() is None:
                if port_open(address):
                    self.address = address
                    return address
                time.sleep(0.05)
            self._stop_process()
            if self._port:
                break
        text = (Path(self._dir.name) / "mosquitto.log").read_text(errors="replace").strip().splitlines()
        raise InputError(f"mosquitto did not start on {LOOPBACK}: {text[-1] if text else 'no output'}")

    def _stop_process(self) -> None:
        p = self.process
        if p is not None and p.poll() is None:
            p.terminate()
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)
        self.process = None
        log = getattr(self, "_log", None)
        if log is not None:
            log.close()
            self._log = None

    def stop(self) -> None:
        self._stop_process()
        if self._dir is not None:
            self._dir.cleanup()
            self._dir = None

    def __enter__(self) -> LocalBroker:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
