"""MAVLink 2 message signing (https://mavlink.io/en/guide/message_signing.html).

The key is 32 bytes, loaded from a file or an environment variable. A link with a
`SigningConfig` signs everything it sends and, when `require_signed`, drops every incoming
message that is unsigned or badly signed (counted in the link's stats), except the message
ids in `allow_unsigned_ids` (the spec suggests a system may accept e.g. RADIO_STATUS).

Timestamps (spec "Timestamp"): units of 10 us since 2015-01-01 00:00:00 UTC, strictly
increasing per (link id, system, component) stream. pymavlink only increments its counter per
signed message; `refresh_timestamp` moves it forward to the wall clock before each send, so a
long-running link stays near real time while never going backwards.
"""

from __future__ import annotations

import hashlib
import os
import string
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from guidance.mavlink.errors import SigningError

__all__ = ["KEY_LEN", "SigningConfig", "load_key", "now_timestamp", "refresh_timestamp"]

KEY_LEN = 32
# 2015-01-01T00:00:00Z, the epoch of MAVLink signing timestamps
SIGNING_EPOCH_UNIX_S = 1420070400


def now_timestamp() -> int:
    """The current signing timestamp: 10-us units since 2015-01-01 UTC."""
    return max(0, (time.time_ns() // 10_000) - SIGNING_EPOCH_UNIX_S * 100_000)


@dataclass(frozen=True, slots=True)
class SigningConfig:
    """How one link signs: the 32-byte secret key, the link id, what is accepted unsigned."""

    key: bytes = field(repr=False)
    link_id: int = 0
    sign_outgoing: bool = True
    require_signed: bool = True
    allow_unsigned_ids: frozenset[int] = frozenset()

    def __post_init__(self) -> None:
        if not isinstance(self.key, bytes) or len(self.key) != KEY_LEN:
            got = len(self.key) if isinstance(self.key, bytes) else type(self.key).__name__
            raise SigningError("SigningConfig", f"the key must be {KEY_LEN} bytes, got {got}")
        if not 0 <= self.link_id <= 255:
            raise SigningError("SigningConfig", f"link_id must be 0..255, got {self.link_id}")

    @classmethod
    def load(
        cls, key_env: str | None = None, key_file: str | os.PathLike[str] | None = None, **kw: Any
    ) -> SigningConfig:
        """`SigningConfig(load_key(key_env, key_file), **kw)`."""
        return cls(load_key(key_env=key_env, key_file=key_file), **kw)

    def apply(self, mav: Any, *, outgoing: bool) -> None:
        """Set up a pymavlink `MAVLink` codec object: as the encoder (outgoing) or a decoder."""
        s = mav.signing
        s.secret_key = self.key
        s.link_id = self.link_id
        s.sign_outgoing = outgoing and self.sign_outgoing
        s.timestamp = now_timestamp()
        if self.require_signed:
            allowed = self.allow_unsigned_ids
            # pymavlink calls this for unsigned (and badly signed) frames; False drops them.
            s.allow_unsigned_callback = lambda _mav, msg_id: msg_id in allowed
        else:
            s.allow_unsigned_callback = lambda _mav, _msg_id: True


def refresh_timestamp(mav: Any) -> None:
    """Move a codec's signing timestamp up to now (never back); call before signing a frame."""
    now = now_timestamp()
    if now > mav.signing.timestamp:
        mav.signing.timestamp = now


def _key_from_text(text: str, source: str) -> bytes:
    t = text.strip()
    if not t:
        raise SigningError(source, "empty")
    if len(t) == 2 * KEY_LEN and all(c in string.hexdigits for c in t):
        return bytes.fromhex(t)
    # MAVProxy's `signing setup PASSPHRASE`: key = sha256(passphrase)
    return hashlib.sha256(t.encode("utf-8")).digest()


def load_key(key_env: str | None = None, key_file: str | os.PathLike[str] | None = None) -> bytes:
    """Load a 32-byte key from the env var `key_env` or the file `key_file` (exactly one).

    Either holds 64 hex characters, or a passphrase hashed with SHA-256 as MAVProxy does; a
    file may also hold exactly 32 raw bytes.
    """
    if (key_env is None) == (key_file is None):
        raise SigningError("signing config", "give exactly one of key_env or key_file")
    if key_env is not None:
        source = f"environment variable {key_env}"
        value = os.environ.get(key_env)
        if value is None:
            raise SigningError(source, "not set")
        return _key_from_text(value, source)
    assert key_file is not None
    source = f"file {os.fspath(key_file)}"
    try:
        raw = Path(key_file).read_bytes()
    except OSError as e:
        raise SigningError(source, e.strerror or str(e)) from None
    stripped = raw.strip()
    if len(stripped) == 2 * KEY_LEN and all(chr(b) in string.hexdigits for b in stripped):
        return bytes.fromhex(stripped.decode("ascii"))
    if len(raw) == KEY_LEN:
        return raw
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise SigningError(
            source, f"neither {KEY_LEN} raw bytes, 64 hex characters nor a text passphrase"
        ) from None
    return _key_from_text(text, source)
