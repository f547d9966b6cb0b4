"""Connection URLs in the two families users already type, parsed into one value object.

MAVSDK (v3 syntax, https://mavsdk.mavlink.io/main/en/cpp/api_changes.html "Connections"):
  udpin://HOST:PORT, udpout://HOST:PORT, tcpin://HOST:PORT, tcpout://HOST:PORT,
  serial:///dev/ttyX:BAUD (serial://COM3:BAUD on Windows).
  Deprecated, accepted with a logged warning: udp://HOST:PORT (= udpin, MAVSDK < 3 listened on
  it; `udp://:14540` listens on all interfaces) and tcp://HOST:PORT (= tcpout).
MAVProxy / pymavlink mavutil (pymavlink/mavutil.py `mavlink_connection`):
  udpin:HOST:PORT, udpout:HOST:PORT, udp:HOST:PORT (= udpin: mavutil opens `udp:` with its
  default input=True, i.e. it binds), tcp:HOST:PORT (= tcpout, mavutil's `mavtcp` client),
  tcpin:HOST:PORT, /dev/ttyX,BAUD (or /dev/ttyX, mavutil's default 115200 baud), COM3,57600.

Nothing is opened here; a bad URL raises `UrlError` naming it and listing the accepted forms.
"""

from __future__ import annotations

import ipaddress
import logging
import re
from dataclasses import dataclass, field
from typing import Literal

from guidance.mavlink.errors import UrlError

__all__ = ["ACCEPTED_FORMS", "ConnectionUrl", "Scheme", "UrlError"]

log = logging.getLogger(__name__)

Scheme = Literal["udpin", "udpout", "tcpin", "tcpout", "serial"]

ACCEPTED_FORMS: tuple[str, ...] = (
    "udpin://HOST:PORT      listen for UDP (MAVSDK); udpin://0.0.0.0:14540 for PX4 SITL",
    "udpout://HOST:PORT     send UDP to HOST:PORT (MAVSDK)",
    "tcpin://HOST:PORT      TCP server (MAVSDK)",
    "tcpout://HOST:PORT     TCP client (MAVSDK); tcpout://127.0.0.1:5760 for ArduPilot SITL",
    "serial:///dev/ttyX:BAUD  serial port (MAVSDK); serial://COM3:57600 on Windows",
    "udp://HOST:PORT, tcp://HOST:PORT  deprecated MAVSDK forms (= udpin, tcpout)",
    "udpin:HOST:PORT, udpout:HOST:PORT, udp:HOST:PORT (= udpin)  MAVProxy / mavutil",
    "tcp:HOST:PORT (= tcpout), tcpin:HOST:PORT  MAVProxy / mavutil",
    "/dev/ttyX,BAUD or /dev/ttyX (115200), COM3,57600  MAVProxy / mavutil serial",
)

# mavutil.mavlink_connection(device) opens a bare serial device at baud=115200 by default.
MAVUTIL_DEFAULT_BAUD = 115200
_MAX_BAUD = 20_000_000

_HOSTNAME_LABEL = re.compile(r"^(?!-)[A-Za-z0-9-]{1,63}(?<!-)$")
_MAVSDK = re.compile(r"^(?P<scheme>[a-z]+)://(?P<rest>.*)$", re.DOTALL)
_MAVUTIL_NET = re.compile(r"^(?P<scheme>udpin|udpout|udp|tcpin|tcp):(?P<rest>.*)$", re.DOTALL)
_WINDOWS_COM = re.compile(r"^COM[1-9][0-9]{0,2}$", re.IGNORECASE)
_SERIAL_DEVICE = re.compile(r"^/[A-Za-z0-9_./+@-]*[A-Za-z0-9_+@-]$")

_NET_SCHEMES: dict[str, Scheme] = {
    "udpin": "udpin",
    "udpout": "udpout",
    "tcpin": "tcpin",
    "tcpout": "tcpout",
}
_DEPRECATED_MAVSDK: dict[str, Scheme] = {"udp": "udpin", "tcp": "tcpout"}
_MAVUTIL_SCHEMES: dict[str, Scheme] = {
    "udpin": "udpin",
    "udpout": "udpout",
    "udp": "udpin",
    "tcpin": "tcpin",
    "tcp": "tcpout",
}


def _fail(text: str, reason: str) -> UrlError:
    return UrlError(text, reason, ACCEPTED_FORMS)


def _check_host(text: str, host: str, scheme: Scheme) -> str:
    """Validate a host: IPv4/IPv6 literal or DNS name; empty means 'any' for listeners."""
    if host == "":
        if scheme in ("udpin", "tcpin"):
            return "0.0.0.0"
        raise _fail(text, f"{scheme} needs the remote host to send to")
    try:
        return str(ipaddress.ip_address(host))
    except ValueError:
        pass
    if re.fullmatch(r"[0-9.]+", host):
        raise _fail(text, f"{host!r} is not a valid IPv4 address")
    labels = host[:-1].split(".") if host.endswith(".") else host.split(".")
    if len(host) > 253 or not all(_HOSTNAME_LABEL.match(label) for label in labels):
        raise _fail(text, f"{host!r} is not a valid host name or IP address")
    return host.lower()


def _check_port(text: str, port_text: str, scheme: Scheme) -> int:
    if not port_text.isdigit() or not port_text.isascii():
        raise _fail(text, f"port {port_text!r} is not a number")
    port = int(port_text)
    # Port 0 ("any free port") only makes sense where we bind.
    low = 0 if scheme in ("udpin", "tcpin") else 1
    if not low <= port <= 65535:
        raise _fail(text, f"port {port} is outside {low}..65535")
    return port


def _check_baud(text: str, baud_text: str) -> int:
    if not baud_text.isdigit() or not baud_text.isascii():
        raise _fail(text, f"baud rate {baud_text!r} is not a number")
    baud = int(baud_text)
    if not 1 <= baud <= _MAX_BAUD:
        raise _fail(text, f"baud rate {baud} is outside 1..{_MAX_BAUD}")
    return baud


def _check_device(text: str, device: str) -> str:
    if _WINDOWS_COM.match(device):
        return device.upper()
    if not _SERIAL_DEVICE.match(device) or "//" in device or "/../" in f"{device}/":
        raise _fail(text, f"{device!r} is not a serial device path (/dev/ttyX or COMn)")
    return device


def _split_host_port(text: str, rest: str, scheme: Scheme) -> tuple[str, int]:
    """HOST:PORT, [IPv6]:PORT or :PORT."""
    if rest.startswith("["):
        close = rest.find("]")
        if close < 0 or rest[close + 1 : close + 2] != ":":
            raise _fail(text, "expected [IPv6]:PORT")
        host, port_text = rest[1:close], rest[close + 2 :]
        try:
            if ipaddress.ip_address(host).version != 6:
                raise ValueError(host)
        except ValueError:
            raise _fail(text, f"{host!r} is not an IPv6 address") from None
    else:
        host, sep, port_text = rest.rpartition(":")
        if not sep:
            raise _fail(text, "expected HOST:PORT")
        if ":" in host:
            raise _fail(text, "an IPv6 host must be written in brackets: [::1]:PORT")
    return _check_host(text, host, scheme), _check_port(text, port_text, scheme)


@dataclass(frozen=True, slots=True)
class ConnectionUrl:
    """One parsed connection endpoint. Equality ignores `text` (how the user spelled it)."""

    scheme: Scheme
    host: str | None = None
    port: int | None = None
    device: str | None = None
    baud: int | None = None
    text: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        # Structural check for direct construction; parse() validates hosts, ports and devices.
        if self.scheme == "serial":
            ok = self.device is not None and self.baud is not None and self.host is None
        else:
            ok = self.host is not None and self.port is not None and self.device is None
        ok = ok and self.scheme in ("udpin", "udpout", "tcpin", "tcpout", "serial")
        if not ok:
            raise _fail(
                self.text or repr(self), "fields do not describe one endpoint of that scheme"
            )
        if not self.text:
            object.__setattr__(self, "text", str(self))

    @classmethod
    def parse(cls, text: str) -> ConnectionUrl:
        """Parse a MAVSDK or MAVProxy/mavutil connection string; raise UrlError if it is neither."""
        if not isinstance(text, str):
            raise _fail(repr(text), "a connection URL must be a string")
        s = text.strip()
        if not s:
            raise _fail(text, "empty")
        if any(c.isspace() for c in s):
            raise _fail(text, "contains white space")

        m = _MAVSDK.match(s)
        if m is not None:
            name, rest = m.group("scheme"), m.group("rest")
            if name == "serial":
                device, sep, baud_text = rest.rpartition(":")
                if not sep or not device:
                    raise _fail(text, "expected serial:///dev/ttyX:BAUD")
                return cls("serial", device=_check_device(text, device),
                           baud=_check_baud(text, baud_text), text=text)  # fmt: skip
            if name in _DEPRECATED_MAVSDK:
                scheme = _DEPRECATED_MAVSDK[name]
                log.warning(
                    "connection URL %r: %s:// is deprecated in MAVSDK; read as %s://, write %s",
                    text,
                    name,
                    scheme,
                    f"{scheme}://{rest}",
                )
            elif name in _NET_SCHEMES:
                scheme = _NET_SCHEMES[name]
            else:
                raise _fail(text, f"unknown scheme {name}://")
            host, port = _split_host_port(text, rest, scheme)
            return cls(scheme, host=host, port=port, text=text)

        m = _MAVUTIL_NET.match(s)
        if m is not None:
            scheme = _MAVUTIL_SCHEMES[m.group("scheme")]
            host, port = _split_host_port(text, m.group("rest"), scheme)
            return cls(scheme, host=host, port=port, text=text)

        if s.startswith("/") or _WINDOWS_COM.match(s.split(",", 1)[0]):
            device, sep, baud_text = s.partition(",")
            baud = _check_baud(text, baud_text) if sep else MAVUTIL_DEFAULT_BAUD
            return cls("serial", device=_check_device(text, device), baud=baud, text=text)

        raise _fail(text, "not a recognised form")

    @property
    def display(self) -> str:
        """For messages: as the user wrote it, with the canonical form when that differs."""
        typed = self.text.strip()
        canonical = str(self)
        return canonical if typed in ("", canonical) else f"{typed} (= {canonical})"

    @property
    def listens(self) -> bool:
        """True where we bind and wait for the peer (udpin, tcpin)."""
        return self.scheme in ("udpin", "tcpin")

    def with_port(self, port: int) -> ConnectionUrl:
        """The same endpoint on another port (tests use free ports)."""
        if self.scheme == "serial":
            raise _fail(self.text, "a serial URL has no port")
        return ConnectionUrl.parse(_net(self.scheme, self.host or "", port))

    def __str__(self) -> str:
        """Canonical MAVSDK form: udpin://0.0.0.0:14540, serial:///dev/ttyUSB0:57600."""
        if self.scheme == "serial":
            # MAVSDK writes serial:///dev/ttyX (the path's own slash after //) and serial://COM3
            return f"serial://{self.device}:{self.baud}"
        return _net(self.scheme, self.host or "", self.port or 0)


def _net(scheme: str, host: str, port: int) -> str:
    shown = f"[{host}]" if ":" in host else host
    return f"{scheme}://{shown}:{port}"
