"""ConnectionUrl: both URL families, canonical form, refusals naming the URL."""

from __future__ import annotations

import logging

import pytest
from hypothesis import given
from hypothesis import strategies as st

from guidance.errors import GuidanceError
from guidance.mavlink.urls import ACCEPTED_FORMS, ConnectionUrl, UrlError

U = ConnectionUrl


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        # MAVSDK
        ("udpin://0.0.0.0:14540", U("udpin", host="0.0.0.0", port=14540)),
        ("udpin://:14540", U("udpin", host="0.0.0.0", port=14540)),
        ("udpout://127.0.0.1:14550", U("udpout", host="127.0.0.1", port=14550)),
        ("tcpin://0.0.0.0:5760", U("tcpin", host="0.0.0.0", port=5760)),
        ("tcpout://127.0.0.1:5760", U("tcpout", host="127.0.0.1", port=5760)),
        ("tcpout://SITL.example.org:5760", U("tcpout", host="sitl.example.org", port=5760)),
        ("udpin://[::1]:14540", U("udpin", host="::1", port=14540)),
        ("serial:///dev/ttyUSB0:57600", U("serial", device="/dev/ttyUSB0", baud=57600)),
        (
            "serial:///dev/serial/by-id/usb-Hex_ProfiCNC_CubeOrange-if00:115200",
            U("serial", device="/dev/serial/by-id/usb-Hex_ProfiCNC_CubeOrange-if00", baud=115200),
        ),
        ("serial://COM3:57600", U("serial", device="COM3", baud=57600)),
        # MAVProxy / mavutil
        ("udpin:0.0.0.0:14550", U("udpin", host="0.0.0.0", port=14550)),
        ("udpout:10.0.0.2:14550", U("udpout", host="10.0.0.2", port=14550)),
        ("udp:127.0.0.1:14550", U("udpin", host="127.0.0.1", port=14550)),
        ("tcp:127.0.0.1:5760", U("tcpout", host="127.0.0.1", port=5760)),
        ("tcpin:0.0.0.0:5760", U("tcpin", host="0.0.0.0", port=5760)),
        ("/dev/ttyACM0,115200", U("serial", device="/dev/ttyACM0", baud=115200)),
        ("/dev/ttyUSB1", U("serial", device="/dev/ttyUSB1", baud=115200)),
        ("COM3,57600", U("serial", device="COM3", baud=57600)),
        ("com12,921600", U("serial", device="COM12", baud=921600)),
        ("  udpin://127.0.0.1:14540\n", U("udpin", host="127.0.0.1", port=14540)),
        ("udpin://127.0.0.1:0", U("udpin", host="127.0.0.1", port=0)),
    ],
)
def test_accepted_forms(text: str, expected: ConnectionUrl) -> None:
    u = ConnectionUrl.parse(text)
    assert u == expected
    assert u.text == text
    assert ConnectionUrl.parse(str(u)) == u


@pytest.mark.parametrize(
    ("text", "canonical"),
    [
        ("udpin://:14540", "udpin://0.0.0.0:14540"),
        ("udp:127.0.0.1:14550", "udpin://127.0.0.1:14550"),
        ("tcp:127.0.0.1:5760", "tcpout://127.0.0.1:5760"),
        ("/dev/ttyACM0", "serial:///dev/ttyACM0:115200"),
        ("COM3,57600", "serial://COM3:57600"),
        ("udpin://[::1]:14540", "udpin://[::1]:14540"),
        ("udpin://[0:0::1]:14540", "udpin://[::1]:14540"),
    ],
)
def test_canonical_str(text: str, canonical: str) -> None:
    assert str(ConnectionUrl.parse(text)) == canonical


@pytest.mark.parametrize(
    ("text", "scheme"), [("udp://:14540", "udpin"), ("tcp://127.0.0.1:5760", "tcpout")]
)
def test_deprecated_mavsdk_forms_warn(
    text: str, scheme: str, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.WARNING, logger="guidance.mavlink.urls"):
        u = ConnectionUrl.parse(text)
    assert u.scheme == scheme
    assert any("deprecated" in r.getMessage() and text in r.getMessage() for r in caplog.records)


def test_current_forms_do_not_warn(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="guidance.mavlink.urls"):
        ConnectionUrl.parse("udpin://0.0.0.0:14540")
        ConnectionUrl.parse("udp:0.0.0.0:14540")  # mavutil's udp: is not deprecated
    assert caplog.records == []


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("", "empty"),
        ("udpin://0.0.0.0", "HOST:PORT"),
        ("udpin://0.0.0.0:", "port"),
        ("udpin://0.0.0.0:14540x", "port"),
        ("udpin://0.0.0.0:70000", "outside"),
        ("udpout://127.0.0.1:0", "outside"),
        ("udpout://:14550", "remote host"),
        ("tcpout://:5760", "remote host"),
        ("udpin://256.1.1.1:14540", "IPv4"),
        ("udpin://bad_host:14540", "host name"),
        ("udpin://::1:14540", "brackets"),
        ("udpin://[127.0.0.1]:14540", "IPv6"),
        ("udpin://[::1]14540", "IPv6"),
        ("http://127.0.0.1:80", "unknown scheme"),
        ("udpin://127.0.0.1:14540 extra", "white space"),
        ("serial:///dev/ttyUSB0", "serial:///dev/ttyX:BAUD"),
        ("serial:///dev/ttyUSB0:fast", "baud"),
        ("serial:///dev/ttyUSB0:0", "baud"),
        ("serial://ttyUSB0:57600", "serial device"),
        ("/dev/ttyUSB0,", "baud"),
        ("/dev/../etc/passwd,57600", "serial device"),
        ("COM0,57600", "not a recognised form"),
        ("127.0.0.1:14550", "not a recognised form"),
        ("udpin:127.0.0.1", "HOST:PORT"),
        ("14550", "not a recognised form"),
    ],
)
def test_refused_with_url_and_forms(text: str, reason: str) -> None:
    with pytest.raises(UrlError) as info:
        ConnectionUrl.parse(text)
    msg = str(info.value)
    assert repr(text) in msg
    assert reason in msg
    for form in ACCEPTED_FORMS:
        assert form in msg
    assert isinstance(info.value, GuidanceError)
    assert info.value.url == text


def test_non_string_is_refused() -> None:
    with pytest.raises(UrlError, match="must be a string"):
        ConnectionUrl.parse(14540)  # type: ignore[arg-type]


def test_direct_construction_is_checked_and_value_semantics() -> None:
    with pytest.raises(UrlError):
        ConnectionUrl("serial", host="127.0.0.1", port=1)
    with pytest.raises(UrlError):
        ConnectionUrl("udpin", host="127.0.0.1")
    a = ConnectionUrl.parse("udp:127.0.0.1:14550")
    b = ConnectionUrl.parse("udpin://127.0.0.1:14550")
    assert a == b and hash(a) == hash(b) and a.text != b.text
    with pytest.raises(AttributeError):
        a.port = 1  # type: ignore[misc]
    assert a.display == "udp:127.0.0.1:14550 (= udpin://127.0.0.1:14550)"
    assert b.display == "udpin://127.0.0.1:14550"
    assert a.listens and not ConnectionUrl.parse("tcp:127.0.0.1:1").listens
    assert a.with_port(9999) == ConnectionUrl.parse("udpin://127.0.0.1:9999")


# ---- property: parse(str(u)) == u over generated values --------------------------------

label = st.from_regex(r"[a-z0-9]([a-z0-9-]{0,10}[a-z0-9])?", fullmatch=True)
hostnames = (
    st.lists(label, min_size=1, max_size=4)
    .map(".".join)
    .filter(lambda h: not all(c.isdigit() or c == "." for c in h))
)
ipv4 = st.ip_addresses(v=4).map(str)
ipv6 = st.ip_addresses(v=6).map(str)
hosts = st.one_of(hostnames, ipv4, ipv6)
net_urls = st.builds(
    lambda scheme, host, port: U(scheme, host=host, port=port),
    st.sampled_from(["udpin", "udpout", "tcpin", "tcpout"]),
    hosts,
    st.integers(1, 65535),
)
devices = st.one_of(
    st.from_regex(r"/dev/[A-Za-z][A-Za-z0-9_]{0,12}", fullmatch=True),
    st.integers(1, 256).map(lambda n: f"COM{n}"),
)
serial_urls = st.builds(
    lambda d, b: U("serial", device=d, baud=b), devices, st.integers(1, 4_000_000)
)


@given(st.one_of(net_urls, serial_urls))
def test_parse_str_round_trip(u: ConnectionUrl) -> None:
    assert ConnectionUrl.parse(str(u)) == u


@given(
    st.one_of(hostnames, ipv4),  # mavutil has no IPv6 form
    st.integers(1, 65535),
    st.sampled_from(["udpin", "udpout", "udp", "tcpin", "tcp"]),
)
def test_mavutil_and_mavsdk_spellings_agree(host: str, port: int, name: str) -> None:
    mavutil = ConnectionUrl.parse(f"{name}:{host}:{port}")
    mavsdk = {"udp": "udpin", "tcp": "tcpout"}.get(name, name)
    assert mavutil == ConnectionUrl.parse(f"{mavsdk}://{host}:{port}")


@given(st.text(max_size=40))
def test_arbitrary_text_parses_or_raises_url_error(text: str) -> None:
    try:
        u = ConnectionUrl.parse(text)
    except UrlError as e:
        assert e.url == text
    else:
        assert ConnectionUrl.parse(str(u)) == u
