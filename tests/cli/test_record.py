"""trajectories.csv and metrics.json writers."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from guidance.core.scenario import Scenario
from guidance.metrics import compute_metrics
from guidance.record import (
    CSV_COLUMNS,
    metrics_json_text,
    write_metrics_json,
    write_trajectories_csv,
)
from guidance.trajectory import Trajectory


def test_csv_has_one_row_per_sample_and_aircraft(
    tmp_path: Path, flight: tuple[Scenario, Trajectory]
) -> None:
    _, tr = flight
    path = write_trajectories_csv(tmp_path / "sub" / "trajectories.csv", tr)
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0].keys()) == CSV_COLUMNS
    assert len(rows) == 11 * 2
    assert [r["aircraft"] for r in rows[:4]] == ["f", "l", "f", "l"]
    r = rows[2 * 7 + 1]  # t = 7, leader
    assert float(r["t_s"]) == 7.0 and float(r["x_m"]) == 7.0 and float(r["y_m"]) == 0.0
    assert float(r["speed_m_s"]) == 1.0 and float(r["speed_cmd_m_s"]) == 1.5


def test_csv_headings_in_enu_radians_and_compass_degrees(
    tmp_path: Path, flight: tuple[Scenario, Trajectory]
) -> None:
    _, tr = flight
    path = write_trajectories_csv(tmp_path / "t.csv", tr)
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    f0, l0, f1 = rows[0], rows[1], rows[2]
    # follower at t = 0 heads north: ENU pi/2, compass 0; the leader east: ENU 0, compass 90
    assert float(f0["heading_rad"]) == pytest.approx(math.pi / 2, abs=1e-6)
    assert float(f0["heading_compass_deg"]) == 0.0
    assert float(l0["heading_rad"]) == 0.0 and float(l0["heading_compass_deg"]) == 90.0
    # no command sent at t = 0: empty cells, not 'nan'
    assert f0["heading_cmd_rad"] == "" and f0["heading_cmd_compass_deg"] == ""
    assert f0["speed_cmd_m_s"] == ""
    # commanded south at t = 1: ENU -pi/2, compass 180
    assert float(f1["heading_cmd_rad"]) == pytest.approx(-math.pi / 2, abs=1e-6)
    assert float(f1["heading_cmd_compass_deg"]) == 180.0


def test_metrics_json_has_no_nan_and_round_trips(
    tmp_path: Path, flight: tuple[Scenario, Trajectory]
) -> None:
    sc, tr = flight
    m = compute_metrics(sc, tr)
    m["extra"] = {"nan": float("nan"), "inf": np.float64(np.inf), "arr": np.array([1.0, np.nan])}
    path = write_metrics_json(tmp_path / "metrics.json", m)
    text = path.read_text(encoding="utf-8")
    assert "NaN" not in text and "Infinity" not in text
    back = json.loads(text)
    assert back["extra"] == {"nan": None, "inf": None, "arr": [1.0, None]}
    assert back["reached"] is True and back["arrival_s"] == {"f": 10.0, "l": 10.0}
    assert list(back) == list(m)  # the dict's order is kept
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]  # no temporary left


def test_metrics_json_drops_binary_noise_only() -> None:
    back = json.loads(metrics_json_text({"a": 10.700000000000001, "b": 0.123456789012, "c": 3}))
    assert back == {"a": 10.7, "b": 0.123456789012, "c": 3}


def test_metrics_json_refuses_what_json_cannot_hold() -> None:
    with pytest.raises(TypeError, match=r"metrics\.when"):
        metrics_json_text({"when": object()})


def test_writer_replaces_an_old_file(tmp_path: Path) -> None:
    path = tmp_path / "metrics.json"
    path.write_text("old and longer than the new one " * 10, encoding="utf-8")
    write_metrics_json(path, {"a": 1})
    assert json.loads(path.read_text(encoding="utf-8")) == {"a": 1}
