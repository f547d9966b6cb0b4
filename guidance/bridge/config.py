"""Broker URL and bridge configuration: small validated values, built once at start."""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from guidance.bridge.errors import BridgeConfigError

DEFAULT_PORTS = {"mqtt": 1883, "mqtts": 8883}
DEFAULT_PREFIX = "ltm-guidance"
_PREFIX_RE = re.compile(r"^[A-Za-z0-9_.\-]+(/[A-Za-z0-9_.\-]+)*$")


@dataclass(frozen=True, slots=True)
class BrokerUrl:
    """`mqtt://HOST[:1883]` or `mqtts://HOST[:8883]` (TLS). Credentials never live in the URL."""

    scheme: str
    host: str
    port: int

    @property
    def tls(self) -> bool:
        return self.scheme == "mqtts"

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.scheme}://{host}:{self.port}"

    @classmethod
    def parse(cls, text: str) -> BrokerUrl:
        """Parse a broker URL; a malformed one raises BridgeConfigError naming what was wrong."""
        try:
            parts = urlsplit(text.strip())
            port = parts.port
        except ValueError as exc:
            raise BridgeConfigError("url", f"{text!r} is not a broker URL ({exc})") from None
        scheme = parts.scheme.lower()
        if scheme not in DEFAULT_PORTS:
            raise BridgeConfigError(
                "url", f"{text!r}: scheme must be mqtt:// or mqtts:// (TLS), not {scheme!r}"
            )
        if parts.password is not None or parts.username is not None:
            raise BridgeConfigError(
                "url",
                f"{scheme}://...: put the user in bridge.mqtt.username and the password in an "
                "environment variable named by password_env, not in the URL",
            )
        if not parts.hostname:
            raise BridgeConfigError("url", f"{text!r} has no host")
        if parts.path not in ("", "/") or parts.query or parts.fragment:
            raise BridgeConfigError("url", f"{text!r}: no path, query or fragment expected")
        return cls(scheme, parts.hostname, port if port is not None else DEFAULT_PORTS[scheme])


@dataclass(frozen=True, slots=True)
class Topics:
    """The topic layout under one prefix."""

    prefix: str

    @property
    def state(self) -> str:
        return f"{self.prefix}/state"

    @property
    def events(self) -> str:
        return f"{self.prefix}/events"

    @property
    def metrics(self) -> str:
        return f"{self.prefix}/metrics"

    @property
    def status(self) -> str:
        return f"{self.prefix}/status"

    @property
    def cmd(self) -> str:
        return f"{self.prefix}/cmd"

    @property
    def ack(self) -> str:
        return f"{self.prefix}/cmd/ack"


@dataclass(frozen=True, slots=True)
class MqttConfig:
    """Everything the bridge needs; `password` is already resolved from its variable."""

    url: BrokerUrl
    topic_prefix: str = DEFAULT_PREFIX
    client_id: str | None = None
    username: str | None = None
    password: str | None = None
    ca_file: Path | None = None
    state_rate_hz: float = 5.0
    near_miss_margin_m: float = 0.25  # read by the service, which owns the geometry
    mission_name: str | None = None
    # bridge tuning (not in the mission file; defaults suit a ground station)
    keepalive_s: int = 10
    connect_timeout_s: float = 5.0
    event_buffer: int = 10_000  # QoS 1 messages kept while the broker is away
    max_payload_bytes: int = 16_384  # a larger command is refused unread
    backoff_initial_s: float = 0.1
    backoff_max_s: float = 2.0

    def __post_init__(self) -> None:
        if not _PREFIX_RE.match(self.topic_prefix):
            raise BridgeConfigError(
                "topic_prefix",
                f"{self.topic_prefix!r}: expected words of [A-Za-z0-9_.-] separated by '/', "
                "no wildcards, no leading or trailing '/'",
            )
        if not (math.isfinite(self.state_rate_hz) and 0.0 < self.state_rate_hz <= 100.0):
            raise BridgeConfigError(
                "state_rate_hz", f"expected 0 < rate <= 100 Hz, got {self.state_rate_hz}"
            )
        if not (math.isfinite(self.near_miss_margin_m) and self.near_miss_margin_m >= 0.0):
            raise BridgeConfigError(
                "near_miss_margin_m", f"expected a margin >= 0 m, got {self.near_miss_margin_m}"
            )
        if self.event_buffer < 1 or self.max_payload_bytes < 64 or self.keepalive_s < 1:
            raise BridgeConfigError(
                "event_buffer", "event_buffer >= 1, max_payload_bytes >= 64, keepalive_s >= 1"
            )
        if self.ca_file is not None and not self.ca_file.is_file():
            raise BridgeConfigError("tls.ca_file", f"{self.ca_file}: no such file")
        if self.ca_file is not None and not self.url.tls:
            raise BridgeConfigError(
                "tls.ca_file", f"a CA file needs an mqtts:// URL, not {self.url}"
            )
        if self.password is not None and self.username is None:
            raise BridgeConfigError("username", "a password was given without a username")

    @property
    def topics(self) -> Topics:
        return Topics(self.topic_prefix)

    @property
    def effective_client_id(self) -> str:
        return self.client_id or f"{self.topic_prefix.replace('/', '-')}-service"

    @classmethod
    def from_fields(
        cls,
        url: str,
        *,
        topic_prefix: str = DEFAULT_PREFIX,
        client_id: str | None = None,
        username: str | None = None,
        password_env: str | None = None,
        ca_file: str | Path | None = None,
        state_rate_hz: float = 5.0,
        near_miss_margin_m: float = 0.25,
        mission_name: str | None = None,
        environ: Mapping[str, str] | None = None,
        **tuning: Any,
    ) -> MqttConfig:
        """Build from the mission's `bridge.mqtt` fields (or `--mqtt URL`); reads password_env."""
        env = os.environ if environ is None else environ
        password: str | None = None
        if password_env:
            if password_env not in env:
                raise BridgeConfigError(
                    "password_env", f"environment variable {password_env} is not set"
                )
            password = env[password_env]
        return cls(
            url=BrokerUrl.parse(url),
            topic_prefix=topic_prefix,
            client_id=client_id,
            username=username,
            password=password,
            ca_file=Path(ca_file) if ca_file is not None else None,
            state_rate_hz=state_rate_hz,
            near_miss_margin_m=near_miss_margin_m,
            mission_name=mission_name,
            **tuning,
        )

    @classmethod
    def from_mission(
        cls,
        section: Any,
        *,
        url_override: str | None = None,
        mission_name: str | None = None,
        environ: Mapping[str, str] | None = None,
        base_dir: str | Path | None = None,
    ) -> MqttConfig:
        """From the mission's typed `bridge.mqtt` section (attribute access); `--mqtt` wins.

        A relative `tls.ca_file` is taken relative to `base_dir` (the mission file's folder).
        """
        tls = getattr(section, "tls", None)
        ca = getattr(tls, "ca_file", None) if tls is not None else None
        if ca is not None and base_dir is not None and not Path(ca).is_absolute():
            ca = Path(base_dir) / ca
        url = url_override or section.url
        return cls.from_fields(
            url,
            topic_prefix=section.topic_prefix,
            client_id=getattr(section, "client_id", None),
            username=getattr(section, "username", None),
            password_env=getattr(section, "password_env", None),
            ca_file=ca,
            state_rate_hz=section.state_rate_hz,
            near_miss_margin_m=section.near_miss_margin_m,
            mission_name=mission_name,
            environ=environ,
        )
