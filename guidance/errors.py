"""One exception root for the ground station; messages are built from their arguments."""

from __future__ import annotations


class GuidanceError(Exception):
    """Root of every error the guidance package raises on purpose."""


class MissionError(GuidanceError):
    """A mission file is unreadable or invalid: names the file, the field and what was expected."""

    def __init__(self, path: str, field: str, expected: str, line: int | None = None) -> None:
        self.path = path
        self.field = field
        self.expected = expected
        self.line = line  # 1-based line in the file, when known
        place = f"{path}:{line}" if line is not None else path
        where = f"{place}: {field}" if field else place
        super().__init__(f"{where}: {expected}")
