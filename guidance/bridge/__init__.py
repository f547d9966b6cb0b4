"""MQTT bridge: the fleet's state, events and metrics out; validated operator commands in."""

from guidance.bridge.config import BrokerUrl, MqttConfig, Topics
from guidance.bridge.errors import (
    BridgeConfigError,
    BridgeError,
    BrokerAuthError,
    BrokerUnavailable,
)
from guidance.bridge.mqtt import BridgeStats, MqttBridge
from guidance.bridge.schema import SCHEMA_VERSION

__all__ = [
    "SCHEMA_VERSION",
    "BridgeConfigError",
    "BridgeError",
    "BridgeStats",
    "BrokerAuthError",
    "BrokerUnavailable",
    "BrokerUrl",
    "MqttBridge",
    "MqttConfig",
    "Topics",
]
