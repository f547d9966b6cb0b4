"""MAVLink layer: URLs, transports, the link (codec, heartbeat, acks), signing, tlogs.

Knows no guidance law. Errors live in `guidance.mavlink.errors` and are re-exported here.
"""

from guidance.mavlink.errors import (
    CommandRejected,
    CommandTimeout,
    LinkError,
    LinkTimeout,
    NotConnected,
    SigningError,
    UrlError,
)

__all__ = [
    "CommandRejected",
    "CommandTimeout",
    "LinkError",
    "LinkTimeout",
    "NotConnected",
    "SigningError",
    "UrlError",
]
