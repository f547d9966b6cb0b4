"""trajectories.png and formation_error.png: files made, sized, and drawing what they claim."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.image import imread

from guidance.core.scenario import Scenario
from guidance.metrics import compute_metrics
from guidance.report import DPI, plot_formation_error, plot_trajectories
from guidance.trajectory import Trajectory

from .conftest import two_aircraft


def _red_pixels(path: Path) -> int:
    img = imread(str(path))
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(np.sum((r > 0.7) & (g < 0.3) & (b < 0.3)))


def test_trajectories_png(tmp_path: Path, flight: tuple[Scenario, Trajectory]) -> None:
    sc, tr = flight
    m = compute_metrics(sc, tr)
    path = plot_trajectories(sc, tr, tmp_path / "a" / "trajectories.png", title="t", metrics=m)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = imread(str(path))
    assert img.shape[0] == round(7.4 * DPI) and img.shape[1] == round(9.2 * DPI)
    # the obstacle's limit-safety circle is drawn in red, a colour no aircraft uses
    assert _red_pixels(path) > 100


def test_no_obstacle_no_safety_circle(tmp_path: Path) -> None:
    sc, tr = two_aircraft(obstacles=False)
    m = compute_metrics(sc, tr)
    assert m["min_clearance_m"] is None  # the summary line copes with n/a values
    path = plot_trajectories(sc, tr, tmp_path / "trajectories.png", metrics=m)
    assert _red_pixels(path) == 0


def test_formation_error_png(tmp_path: Path, flight: tuple[Scenario, Trajectory]) -> None:
    sc, tr = flight
    path = plot_formation_error(sc, tr, tmp_path / "formation_error.png", title="t")
    img = imread(str(path))
    assert img.shape[0] == round(6.4 * DPI) and img.shape[1] == round(8.0 * DPI)
    assert float(np.std(img[..., :3])) > 0.05  # not a blank canvas
