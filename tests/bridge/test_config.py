"""Broker URLs and bridge configuration, including the mission's `bridge.mqtt` section."""

from __future__ import annotations

from pathlib import Path

import pytest

from guidance.bridge import BridgeConfigError, BrokerUrl, MqttConfig
from guidance.mission import MqttSpec


@pytest.mark.parametrize(
    ("text", "scheme", "host", "port"),
    [
        ("mqtt://broker:1883", "mqtt", "broker", 1883),
        ("mqtt://127.0.0.1", "mqtt", "127.0.0.1", 1883),
        ("mqtts://gcs.example.org", "mqtts", "gcs.example.org", 8883),
        ("MQTTS://host:9999/", "mqtts", "host", 9999),
        ("mqtt://[::1]:1884", "mqtt", "::1", 1884),
    ],
)
def test_broker_urls(text: str, scheme: str, host: str, port: int) -> None:
    url = BrokerUrl.parse(text)
    assert (url.scheme, url.host, url.port, url.tls) == (scheme, host, port, scheme == "mqtts")
    assert BrokerUrl.parse(str(url)) == url


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("tcp://host:1883", "scheme must be mqtt:// or mqtts://"),
        ("ws://host:9001", "scheme must be"),
        ("mqtt://user:pw@host", "password_env"),
        ("mqtt://:1883", "no host"),
        ("mqtt://host:99999", "not a broker URL"),
        ("mqtt://host/topic", "no path"),
        ("host:1883", "scheme"),
    ],
)
def test_bad_broker_urls_name_what_is_wrong(text: str, says: str) -> None:
    with pytest.raises(BridgeConfigError) as err:
        BrokerUrl.parse(text)
    assert says in str(err.value)
    assert str(err.value).startswith("bridge.mqtt.url:")


def test_password_comes_from_the_named_variable() -> None:
    cfg = MqttConfig.from_fields(
        "mqtt://h", username="gcs", password_env="PW", environ={"PW": "s3cret"}
    )
    assert (cfg.username, cfg.password) == ("gcs", "s3cret")
    with pytest.raises(BridgeConfigError, match="environment variable NOPE is not set"):
        MqttConfig.from_fields("mqtt://h", username="gcs", password_env="NOPE", environ={})


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"topic_prefix": "a/#"}, "topic_prefix"),
        ({"topic_prefix": "/a"}, "topic_prefix"),
        ({"topic_prefix": ""}, "topic_prefix"),
        ({"state_rate_hz": 0.0}, "state_rate_hz"),
        ({"state_rate_hz": float("nan")}, "state_rate_hz"),
        ({"near_miss_margin_m": -1.0}, "near_miss_margin_m"),
        ({"ca_file": "/no/such/ca.pem"}, "tls.ca_file"),
    ],
)
def test_bad_settings_are_refused(kw: dict[str, object], field: str) -> None:
    url = "mqtts://h" if "ca_file" in kw else "mqtt://h"
    with pytest.raises(BridgeConfigError) as err:
        MqttConfig.from_fields(url, **kw)  # type: ignore[arg-type]
    assert err.value.field == field


def test_ca_file_needs_tls(tmp_path: Path) -> None:
    ca = tmp_path / "ca.pem"
    ca.write_text("x")
    with pytest.raises(BridgeConfigError, match="needs an mqtts:// URL"):
        MqttConfig.from_fields("mqtt://h", ca_file=ca)


def test_topics_and_client_id() -> None:
    cfg = MqttConfig.from_fields("mqtt://h", topic_prefix="fleet/a")
    t = cfg.topics
    assert (t.state, t.events, t.metrics, t.status, t.cmd, t.ack) == (
        "fleet/a/state",
        "fleet/a/events",
        "fleet/a/metrics",
        "fleet/a/status",
        "fleet/a/cmd",
        "fleet/a/cmd/ack",
    )
    assert cfg.effective_client_id == "fleet-a-service"


def test_from_the_mission_section(tmp_path: Path) -> None:
    (tmp_path / "certs").mkdir()
    (tmp_path / "certs" / "ca.pem").write_text("x")
    spec = MqttSpec.model_validate(
        {
            "url": "mqtts://broker:8883",
            "topic_prefix": "ops/fig8",
            "client_id": "gcs-1",
            "username": "gcs",
            "password_env": "MQTT_PASSWORD",
            "tls": {"ca_file": "certs/ca.pem"},
            "state_rate_hz": 2.0,
            "near_miss_margin_m": 1.0,
        }
    )
    cfg = MqttConfig.from_mission(
        spec, mission_name="fig8", environ={"MQTT_PASSWORD": "pw"}, base_dir=tmp_path
    )
    assert str(cfg.url) == "mqtts://broker:8883"
    assert (cfg.topic_prefix, cfg.client_id, cfg.username, cfg.password) == (
        "ops/fig8",
        "gcs-1",
        "gcs",
        "pw",
    )
    assert cfg.ca_file == tmp_path / "certs" / "ca.pem"
    assert (cfg.state_rate_hz, cfg.near_miss_margin_m, cfg.mission_name) == (2.0, 1.0, "fig8")
    # `--mqtt URL` overrides the mission's URL (here: plain, so the CA file is refused)
    with pytest.raises(BridgeConfigError, match=r"tls\.ca_file"):
        MqttConfig.from_mission(
            spec, url_override="mqtt://other", environ={"MQTT_PASSWORD": "pw"}, base_dir=tmp_path
        )
    plain = MqttSpec.model_validate({"url": "mqtt://broker:1883"})
    cfg2 = MqttConfig.from_mission(plain, url_override="mqtt://other:1999")
    assert str(cfg2.url) == "mqtt://other:1999" and cfg2.topic_prefix == "ltm-guidance"
    assert cfg2.state_rate_hz == 5.0
