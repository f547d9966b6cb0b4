"""Errors of the MQTT bridge; all are `GuidanceError`s and name the broker or field at fault."""

from __future__ import annotations

from guidance.errors import GuidanceError


class BridgeError(GuidanceError):
    """Root of the bridge's errors."""


class BridgeConfigError(BridgeError):
    """The bridge's configuration (URL, TLS file, password variable, rate) is invalid."""

    def __init__(self, field: str, expected: str) -> None:
        self.field = field
        self.expected = expected
        super().__init__(f"bridge.mqtt.{field}: {expected}")


class BrokerAuthError(BridgeError):
    """The broker refused our credentials at start: a configuration error, not a crash loop."""

    def __init__(self, url: str, reason: str) -> None:
        self.url = url
        self.reason = reason
        super().__init__(
            f"MQTT broker {url} refused the connection: {reason} "
            "(check bridge.mqtt.username and the password variable named by password_env)"
        )


class BrokerUnavailable(BridgeError):
    """The broker could not be reached at start within the connect timeout."""

    def __init__(self, url: str, reason: str) -> None:
        self.url = url
        self.reason = reason
        super().__init__(f"MQTT broker {url} is not reachable: {reason}")
