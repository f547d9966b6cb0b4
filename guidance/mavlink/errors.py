"""Errors of the MAVLink layer: one root (`LinkError`), messages built from the arguments."""

from __future__ import annotations

from guidance.errors import GuidanceError


class LinkError(GuidanceError):
    """Root of every error the MAVLink layer raises on purpose."""


class UrlError(LinkError):
    """A connection URL is not one of the accepted forms; names the URL and lists the forms."""

    def __init__(self, url: str, reason: str, accepted: tuple[str, ...]) -> None:
        self.url = url
        self.reason = reason
        self.accepted = accepted
        forms = "\n  ".join(accepted)
        super().__init__(f"bad connection URL {url!r}: {reason}\naccepted forms:\n  {forms}")


class LinkTimeout(LinkError):
    """Nothing (or not what was awaited) was heard on a link within the given time."""

    def __init__(self, url: str, seconds: float, what: str = "a heartbeat") -> None:
        self.url = url
        self.seconds = seconds
        self.what = what
        super().__init__(f"no {what} on {url} within {seconds:g} s")


class NotConnected(LinkError):
    """A message cannot be sent: the link is closed, or the peer has never been heard."""

    def __init__(self, url: str, reason: str) -> None:
        self.url = url
        self.reason = reason
        super().__init__(f"{url}: not connected: {reason}")


def _command_name(command: int) -> str:
    from pymavlink.dialects.v20 import common

    entry = common.enums["MAV_CMD"].get(command)
    return str(entry.name) if entry is not None else f"MAV_CMD {command}"


def _result_name(result: int) -> str:
    from pymavlink.dialects.v20 import common

    entry = common.enums["MAV_RESULT"].get(result)
    return str(entry.name) if entry is not None else f"MAV_RESULT {result}"


class CommandRejected(LinkError):
    """The vehicle answered a command with a result other than ACCEPTED (or IN_PROGRESS)."""

    def __init__(self, command: int, result: int, system_id: int | None = None) -> None:
        self.command = command
        self.result = result
        self.system_id = system_id
        self.command_name = _command_name(command)
        self.result_name = _result_name(result)
        who = f" by system {system_id}" if system_id is not None else ""
        super().__init__(f"{self.command_name} rejected{who}: {self.result_name}")


class CommandTimeout(LinkError):
    """No COMMAND_ACK for a command after every allowed attempt."""

    def __init__(
        self, command: int, system_id: int, url: str, attempts: int = 1, timeout_s: float = 0.0
    ) -> None:
        self.command = command
        self.system_id = system_id
        self.url = url
        self.attempts = attempts
        self.timeout_s = timeout_s
        self.command_name = _command_name(command)
        super().__init__(
            f"{self.command_name} to system {system_id} on {url}: no COMMAND_ACK after "
            f"{attempts} attempt(s) of {timeout_s:g} s"
        )


class SigningError(LinkError):
    """A signing key cannot be loaded or is malformed; names where it came from."""

    def __init__(self, source: str, reason: str) -> None:
        self.source = source
        self.reason = reason
        super().__init__(f"signing key from {source}: {reason}")
