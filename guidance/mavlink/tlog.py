"""Telemetry logs in the .tlog format pymavlink's mavutil / mavlogdump.py and MAVExplorer read.

Each record is an 8-byte big-endian unsigned timestamp (microseconds since the Unix epoch)
followed by one raw MAVLink frame, exactly as sent or received (pymavlink `mavlogfile`
reads `>Q` then the frame). Every record is written with one unbuffered `write`, so a run
that is killed keeps everything up to its last message.
"""

from __future__ import annotations

import os
import struct
import time
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

__all__ = ["TlogWriter"]

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Appends (timestamp, frame) records to a .tlog file; `with TlogWriter(path) as tlog:`."""

    def __init__(self, path: str | os.PathLike[str], *, append: bool = False) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # buffering=0: each record reaches the OS as soon as it is written
        self._file: BinaryIO | None = open(self.path, "ab" if append else "wb", buffering=0)  # noqa: SIM115
        self.records = 0
        self.bytes = 0

    def write(self, frame: bytes, t_us: int | None = None) -> None:
        """Write one raw frame with its timestamp (default: now)."""
        if self._file is None:
            return  # closed: late messages of a closing link are not an error
        if t_us is None:
            t_us = time.time_ns() // 1000
        record = _STAMP.pack(t_us) + frame
        self._file.write(record)
        self.records += 1
        self.bytes += len(record)

    @property
    def closed(self) -> bool:
        return self._file is None

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
