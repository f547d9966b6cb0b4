"""A real MQTT broker for the bridge tests, a real subscriber and a small real producer.

The broker is mosquitto when it is on PATH (.ci/run installs it), else amqtt's pure-Python
broker in a subprocess (set LTM_TEST_BROKER=amqtt to force it). Never a mock.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import AsyncIterator, Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import aiomqtt
import pytest

from guidance.bridge import MqttConfig
from guidance.events import (
    AircraftStatus,
    EventKind,
    FleetSnapshot,
    Phase,
    ServiceEvent,
)

MOSQUITTO = shutil.which("mosquitto") or (
    "/usr/sbin/mosquitto" if Path("/usr/sbin/mosquitto").exists() else None
)
MOSQUITTO_PASSWD = shutil.which("mosquitto_passwd")
USE_AMQTT = os.environ.get("LTM_TEST_BROKER") == "amqtt" or MOSQUITTO is None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Broker:
    """One broker process on a free loopback port; can be killed and restarted on it."""

    def __init__(
        self,
        workdir: Path,
        *,
        passwords: dict[str, str] | None = None,
        tls: tuple[Path, Path, Path] | None = None,  # (ca, cert, key)
    ) -> None:
        self.workdir = workdir
        workdir.mkdir(parents=True, exist_ok=True)
        self.port = free_port()
        self.kind = "amqtt" if USE_AMQTT else "mosquitto"
        self.proc: subprocess.Popen[bytes] | None = None
        self.log = workdir / "broker.log"
        self.tls = tls
        self.plain_port = free_port() if tls else self.port  # subscribers use plain TCP
        if self.kind == "mosquitto":
            self.conf = self._mosquitto_conf(passwords, tls)
        else:
            if passwords or tls:
                raise RuntimeError("password and TLS brokers need mosquitto")
            self.conf = self._amqtt_conf()

    @staticmethod
    def kind_available() -> str:
        return "amqtt" if USE_AMQTT else "mosquitto"

    @property
    def scheme(self) -> str:
        return "mqtts" if self.tls else "mqtt"

    @property
    def url(self) -> str:
        host = "localhost" if self.tls else "127.0.0.1"  # the test certificate names localhost
        return f"{self.scheme}://{host}:{self.port}"

    def _mosquitto_conf(
        self, passwords: dict[str, str] | None, tls: tuple[Path, Path, Path] | None
    ) -> Path:
        lines = [
            f"listener {self.port} 127.0.0.1",
            # persistence: sessions of persistent subscribers survive a restart (SIGTERM
            # saves the database; autosave covers most of a SIGKILL)
            "persistence true",
            f"persistence_location {self.workdir}/",
            "autosave_interval 1",
            "log_dest stderr",
            "log_type error",
            "log_type warning",
        ]
        if os.geteuid() == 0:
            lines.append("user root")  # mosquitto otherwise drops to a user that cannot write here
        if passwords:
            pw = self.workdir / "passwords"
            for i, (user, password) in enumerate(passwords.items()):
                args = ["-b", "-c"] if i == 0 else ["-b"]
                subprocess.run(
                    [MOSQUITTO_PASSWD or "mosquitto_passwd", *args, str(pw), user, password],
                    check=True,
                    capture_output=True,
                )
            lines += ["allow_anonymous false", f"password_file {pw}"]
        else:
            lines.append("allow_anonymous true")
        if tls:
            ca, cert, key = tls
            # these lines belong to the TLS listener above; a plain one for test subscribers
            lines[1:1] = [f"cafile {ca}", f"certfile {cert}", f"keyfile {key}"]
            lines.append(f"listener {self.plain_port} 127.0.0.1")
        conf = self.workdir / "mosquitto.conf"
        conf.write_text("\n".join(lines) + "\n")
        return conf

    def _amqtt_conf(self) -> Path:
        conf = self.workdir / "amqtt.yaml"
        conf.write_text(
            "listeners:\n"
            "  default:\n"
            "    type: tcp\n"
            f"    bind: 127.0.0.1:{self.port}\n"
            "plugins:\n"
            "  amqtt.plugins.authentication.AnonymousAuthPlugin:\n"
            "    allow_anonymous: true\n"
        )
        return conf

    def start(self) -> None:
        if self.kind == "mosquitto":
            cmd = [str(MOSQUITTO), "-c", str(self.conf)]
        else:
            cmd = [str(Path(sys.executable).parent / "amqtt"), "-c", str(self.conf)]
        logf = self.log.open("ab")
        self.proc = subprocess.Popen(cmd, stdout=logf, stderr=logf)
        logf.close()
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"{self.kind} exited: {self.log.read_text()[-2000:]}")
            with (
                contextlib.suppress(OSError),
                socket.create_connection(("127.0.0.1", self.port), timeout=0.2),
            ):
                return
            time.sleep(0.02)
        raise RuntimeError(f"{self.kind} did not listen on {self.port}")

    def stop(self, sig: int = signal.SIGTERM) -> None:
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        self.proc = None


@pytest.fixture(scope="session")
def broker(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Broker]:
    """One anonymous broker shared by the tests that do not stop it (unique prefixes)."""
    b = Broker(tmp_path_factory.mktemp("broker"))
    b.start()
    yield b
    b.stop()


@pytest.fixture
def own_broker(tmp_path: Path) -> Iterator[Broker]:
    """A broker of this test alone, to kill and restart."""
    b = Broker(tmp_path / "broker")
    b.start()
    yield b
    b.stop(signal.SIGKILL)


@pytest.fixture(scope="session")
def tls_files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """A throw-away CA and a server certificate for localhost / 127.0.0.1 (openssl)."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl is needed to make test certificates")
    d = tmp_path_factory.mktemp("tls")
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]

    def run(*args: str) -> None:
        subprocess.run(["openssl", *args], cwd=d, check=True, capture_output=True)

    run(
        "req",
        "-x509",
        *ec,
        "-keyout",
        "ca.key",
        "-out",
        "ca.pem",
        "-days",
        "2",
        "-subj",
        "/CN=ltm-guidance test CA",
    )
    run("req", *ec, "-keyout", "server.key", "-out", "server.csr", "-subj", "/CN=localhost")
    (d / "san.ext").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    run(
        "x509",
        "-req",
        "-in",
        "server.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-out",
        "server.pem",
        "-days",
        "2",
        "-extfile",
        "san.ext",
    )
    return d / "ca.pem", d / "server.pem", d / "server.key"


@pytest.fixture
def broker_class() -> type[Broker]:
    return Broker


@pytest.fixture(name="free_port")
def free_port_fixture() -> Callable[[], int]:
    return free_port


@pytest.fixture
def prefix() -> str:
    return f"t{uuid.uuid4().hex[:10]}/fleet"


def bridge_config(broker: Broker, prefix: str, **kw: Any) -> MqttConfig:
    kw.setdefault("backoff_initial_s", 0.05)
    kw.setdefault("backoff_max_s", 0.5)
    kw.setdefault("connect_timeout_s", 3.0)
    return MqttConfig.from_fields(broker.url, topic_prefix=prefix, **kw)


@pytest.fixture
def make_config() -> Callable[..., MqttConfig]:
    return bridge_config


@dataclass
class Received:
    topic: str
    body: dict[str, Any]
    retain: bool
    t: float = field(default_factory=time.monotonic)


class Subscriber:
    """A real aiomqtt client subscribed at QoS 1; reconnects (persistent session if asked)."""

    def __init__(
        self,
        broker: Broker,
        topics: list[str],
        *,
        persistent: bool = False,
        username: str | None = None,
        password: str | None = None,
    ) -> None:
        self.broker = broker
        self.topics = topics
        self.persistent = persistent
        self.client_id = f"sub-{uuid.uuid4().hex[:8]}"
        self.username = username
        self.password = password
        self.received: list[Received] = []
        self.connects = 0
        self._subscribed = asyncio.Event()
        self._task: asyncio.Task[None] | None = None
        self._changed = asyncio.Event()

    async def _run(self) -> None:
        while True:
            try:
                async with aiomqtt.Client(
                    "127.0.0.1",
                    self.broker.plain_port,
                    identifier=self.client_id,
                    clean_session=not self.persistent,
                    username=self.username,
                    password=self.password,
                    keepalive=5,
                    timeout=2.0,
                ) as client:
                    for topic in self.topics:
                        await client.subscribe(topic, qos=1)
                    self.connects += 1
                    self._subscribed.set()
                    async for m in client.messages:
                        if not any(m.topic.matches(t) for t in self.topics):
                            continue  # amqtt 0.12 replays retained messages of other topics
                        payload = m.payload
                        assert isinstance(payload, bytes)
                        self.received.append(Received(str(m.topic), json.loads(payload), m.retain))
                        self._changed.set()
            except aiomqtt.MqttError:
                await asyncio.sleep(0.05)

    async def __aenter__(self) -> Subscriber:
        self._task = asyncio.create_task(self._run())
        await asyncio.wait_for(self._subscribed.wait(), 5.0)
        return self

    async def __aexit__(self, *exc: object) -> None:
        assert self._task is not None
        self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._task

    def on(self, suffix: str) -> list[dict[str, Any]]:
        return [r.body for r in self.received if r.topic.endswith("/" + suffix)]

    async def wait_for(self, predicate: Callable[[], bool], timeout: float = 5.0) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(
                    f"timed out; received {len(self.received)} messages: "
                    + "; ".join(f"{r.topic} {r.body}" for r in self.received[-5:])[:1500]
                )
            self._changed.clear()
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(self._changed.wait(), min(left, 0.1))


@pytest.fixture
def subscriber() -> type[Subscriber]:
    return Subscriber


class Producer:
    """A small real producer: N aircraft flying circles, snapshots and events as a service
    would make them."""

    def __init__(self, n: int = 3) -> None:
        self.n = n
        self.tick = 0
        self.t_s = 0.0

    def snapshot(self) -> FleetSnapshot:
        self.tick += 1
        self.t_s = self.tick * 0.05
        aircraft = []
        for i in range(self.n):
            a = 0.1 * self.t_s + i
            aircraft.append(
                AircraftStatus(
                    id=f"u{i + 1}",
                    system_id=i + 1,
                    phase=Phase.FORMATION if i else Phase.CONNECTING,
                    lat_deg=47.39 + 1e-5 * math.cos(a),
                    lon_deg=8.54 + 1e-5 * math.sin(a),
                    alt_m=50.0,
                    x_m=100.0 * math.cos(a),
                    y_m=100.0 * math.sin(a),
                    heading_rad=a + math.pi / 2,
                    speed_m_s=15.0,
                    link_ok=True,
                    last_seen_s=0.02,
                    distance_to_target_m=float("nan") if i == 0 else 10.0,
                )
            )
        return FleetSnapshot(self.t_s, self.tick, tuple(aircraft), 1.5)

    def event(self, k: int) -> ServiceEvent:
        return ServiceEvent(self.t_s, EventKind.PHASE, f"u{k % self.n + 1}", f"event {k}")


@pytest.fixture
def producer() -> Producer:
    return Producer()


@pytest.fixture
async def running() -> AsyncIterator[list[asyncio.Task[Any]]]:
    """Background tasks a test starts; cancelled at the end."""
    tasks: list[asyncio.Task[Any]] = []
    yield tasks
    for t in tasks:
        t.cancel()
    for t in tasks:
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await t
