"""Writers for the record of a flight: `trajectories.csv` and `metrics.json`.

Both are written atomically (to a temporary file in the same directory, then renamed), so a
reader never sees half a file and an interrupted run never leaves a truncated one behind.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from guidance.trajectory import Trajectory

# One row per sample and aircraft. Headings: the core's ENU radians (CCW from east) and the
# compass degrees (clockwise from north) a pilot reads; commanded values are empty where no
# command was sent.
CSV_COLUMNS: tuple[str, ...] = (
    "t_s",
    "aircraft",
    "x_m",
    "y_m",
    "heading_rad",
    "heading_compass_deg",
    "speed_m_s",
    "heading_cmd_rad",
    "heading_cmd_compass_deg",
    "speed_cmd_m_s",
)


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _compass_deg(psi_rad: np.ndarray[Any, np.dtype[np.float64]]) -> np.ndarray[Any, Any]:
    """ENU radians CCW from east -> compass degrees in [0, 360); NaN stays NaN."""
    deg = np.mod(90.0 - np.degrees(psi_rad), 360.0)
    return np.where(deg >= 360.0, 0.0, deg)


def _cells(values: np.ndarray[Any, Any], fmt: str) -> list[str]:
    return ["" if not math.isfinite(v) else format(v, fmt) for v in values.tolist()]


def trajectories_csv_text(trajectory: Trajectory) -> str:
    """The CSV text of a trajectory (columns `CSV_COLUMNS`, time-major, aircraft in id order)."""
    tr = trajectory
    n_t, n = tr.q.shape[0], tr.n
    t = np.repeat(tr.t, n)
    ids = list(tr.ids) * n_t
    columns = [
        _cells(t, ".4f"),
        ids,
        _cells(tr.q[:, :, 0].reshape(-1), ".4f"),
        _cells(tr.q[:, :, 1].reshape(-1), ".4f"),
        _cells(tr.psi.reshape(-1), ".6f"),
        _cells(_compass_deg(tr.psi.reshape(-1)), ".3f"),
        _cells(tr.v.reshape(-1), ".4f"),
        _cells(tr.heading_cmd.reshape(-1), ".6f"),
        _cells(_compass_deg(tr.heading_cmd.reshape(-1)), ".3f"),
        _cells(tr.speed_cmd.reshape(-1), ".4f"),
    ]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    writer.writerows(zip(*columns, strict=True))
    return buf.getvalue()


def write_trajectories_csv(path: str | Path, trajectory: Trajectory) -> Path:
    """Write `trajectories.csv`; returns the path written."""
    out = Path(path)
    _atomic_write(out, trajectories_csv_text(trajectory))
    return out


def _jsonable(value: Any, where: str = "metrics") -> Any:
    """Plain JSON types; NaN/inf become None; numpy scalars and arrays become Python values."""
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        # 12 significant digits: drops binary noise (10.700000000000001), keeps every real digit
        return float(f"{value:.12g}") if math.isfinite(value) else None
    if isinstance(value, np.ndarray):
        return [_jsonable(v, where) for v in value.tolist()]
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v, f"{where}[{k}]") for k, v in enumerate(value)]
    raise TypeError(f"{where}: {type(value).__name__} is not JSON-serialisable")


def metrics_json_text(metrics: Mapping[str, Any]) -> str:
    """The JSON text of a metrics dict (indented, keys in the dict's order, no NaN)."""
    return json.dumps(_jsonable(metrics), indent=2, allow_nan=False) + "\n"


def write_metrics_json(path: str | Path, metrics: Mapping[str, Any]) -> Path:
    """Write `metrics.json`; returns the path written."""
    out = Path(path)
    _atomic_write(out, metrics_json_text(metrics))
    return out
