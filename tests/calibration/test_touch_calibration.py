"""``ballplate-calibrate touch``: the raw-to-metres map of a simulated 4-wire panel from touches
at known points recovers the panel within 1 mm at the centre and 3 mm at the edges; the
calibration file's ``touch`` section; one-line errors for collinear points, a panel that never
reports a touch and values out of the ADC's range."""

from __future__ import annotations

import csv
import dataclasses
import random
from pathlib import Path

import numpy as np
import pytest

from ballplate.calibration.cli import main
from ballplate.calibration.errors import CalibrationError
from ballplate.calibration.file import (
    default_calibration,
    load_calibration,
    read_sections,
    save_calibration,
    update_calibration_file,
)
from ballplate.calibration.touch import (
    TouchCalibration,
    TouchPoint,
    average_touches,
    fit_touch,
    grid_points,
)
from ballplate.rigs import load_rig
from ballplate.simulated.touch import PanelModel

SENSOR = load_rig("rig-touch").sensor
FULL = SENSOR.full_scale
WEIGHT_N = 0.0027 * 9.80665
REACH_M = 0.13  # the ball's centre stays 20 mm (its radius) inside the 150 mm half plate


def _touch_points(panel: PanelModel, points: list[tuple[float, float]],
                  readings: int = 100) -> list[TouchPoint]:
    out = []
    for x, y in points:
        rows = [panel.read(x, y, 0.0, 0.0, WEIGHT_N) for _ in range(readings)]
        out.append(average_touches(x, y, [(r.raw_x, r.raw_y, r.touched) for r in rows], FULL))
    return out


def _errors_m(cal: TouchCalibration, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """How far the map puts a resting ball from where it is, on the panel without its noise
    (the settling's carry-over from the other axis and Z2 included: the second reading of
    two at each point)."""
    quiet = PanelModel(dataclasses.replace(SENSOR, noise_counts=0.0), random.Random(0))
    counts = []
    for x, y in zip(xs, ys, strict=True):
        quiet.read(x, y, 0.0, 0.0, WEIGHT_N)
        r = quiet.read(x, y, 0.0, 0.0, WEIGHT_N)
        counts.append((r.raw_x, r.raw_y))
    counts = np.array(counts, float)
    mx, my = cal.to_plate(counts[:, 0], counts[:, 1])
    return np.hypot(mx - xs, my - ys)


def test_a_simulated_panel_is_recovered_within_1_mm_centre_3_mm_edges() -> None:
    panel = PanelModel(SENSOR, random.Random(11))
    points = _touch_points(panel, grid_points(REACH_M, REACH_M, 5))
    fit = fit_touch(points, FULL)
    assert fit.calibration.degree == 3 and fit.calibration.points == 25
    g = np.linspace(-REACH_M, REACH_M, 41)
    xs, ys = (a.ravel() for a in np.meshgrid(g, g))
    err = _errors_m(fit.calibration, xs, ys)
    centre = np.hypot(xs, ys) <= 0.03
    edge = np.maximum(abs(xs), abs(ys)) >= 0.75 * REACH_M
    assert err[centre].max() < 1e-3
    assert err[edge].max() < 3e-3
    assert err.max() < 3e-3
    assert fit.calibration.residual_max_m < 1.5e-3
    # an affine map from the same touches cannot follow the edges' bend
    affine = fit_touch(points, FULL, degree=1).calibration
    assert _errors_m(affine, xs, ys)[edge].max() > err[edge].max() * 1.5


def test_three_points_give_an_affine_map() -> None:
    panel = PanelModel(SENSOR, random.Random(12))
    points = _touch_points(panel, [(-0.1, -0.1), (0.1, -0.1), (0.0, 0.1)])
    fit = fit_touch(points, FULL)
    assert fit.calibration.degree == 1
    x, y = fit.calibration.to_plate(*panel.ideal_counts(0.0, 0.0))
    assert abs(x) < 3e-3 and abs(y) < 3e-3
    assert "affine (degree 1) from 3 points" in fit.report(points)


@pytest.mark.parametrize(("points", "message"), [
    ([TouchPoint(0.0, 0.0, 500, 500), TouchPoint(0.1, 0.1, 800, 800)],
     "at least 3 known points, got 2"),
    ([TouchPoint(-0.1, -0.1, 200, 200), TouchPoint(0.0, 0.0, 500, 510),
      TouchPoint(0.1, 0.1, 800, 790)], "the 3 known points lie on one line"),
    ([TouchPoint(-0.1, -0.1, 200, 200), TouchPoint(0.1, -0.1, 1100, 200),
      TouchPoint(0.0, 0.1, 500, 800)], "raw_x = 1100 at a known point is outside the ADC's "
                                       "range 0..1023"),
    ([TouchPoint(-0.1, -0.1, 0, 512), TouchPoint(0.1, -0.1, 0, 512),
      TouchPoint(0.0, 0.1, 0, 512)], "the panel's readings lie on one line"),
])
def test_bad_points_are_one_line_errors(points: list[TouchPoint], message: str) -> None:
    with pytest.raises(CalibrationError, match=message) as info:
        fit_touch(points, FULL)
    assert "\n" not in str(info.value)


def test_a_panel_that_never_reports_a_touch_is_named() -> None:
    panel = PanelModel(SENSOR, random.Random(13))
    rows = [panel.read(0.05, 0.05, 0.0, 0.0, 0.0) for _ in range(50)]  # nothing presses
    with pytest.raises(CalibrationError, match="the panel reported 0 touches in 50 readings "
                                               "with the ball at .50.0, 50.0. mm"):
        average_touches(0.05, 0.05, [(r.raw_x, r.raw_y, r.touched) for r in rows], FULL)


def test_the_touch_section_round_trips_through_the_file(tmp_path: Path) -> None:
    path = tmp_path / "rig.json"
    save_calibration(default_calibration(), path)
    assert load_calibration(path).touch is None
    panel = PanelModel(SENSOR, random.Random(14))
    cal = fit_touch(_touch_points(panel, grid_points(REACH_M, REACH_M, 4), 20), FULL).calibration
    update_calibration_file(path, touch=cal)
    again = load_calibration(path)
    assert again.touch == cal
    assert again.servo == default_calibration().servo
    with pytest.raises(CalibrationError, match="touch.degree = 4 must be 1, 2 or 3"):
        TouchCalibration.from_dict({**cal.to_dict(), "degree": 4})


def _write_csv(path: Path, rows: list[tuple[float, float, int, int, int]]) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["x_m", "y_m", "raw_x", "raw_y", "touched"])
        w.writerows(rows)


def test_the_command_fits_a_csv_of_readings(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                            ) -> None:
    panel = PanelModel(SENSOR, random.Random(15))
    rows = []
    for x, y in grid_points(REACH_M, REACH_M, 5):
        for _ in range(30):
            r = panel.read(x, y, 0.0, 0.0, WEIGHT_N)
            rows.append((x, y, r.raw_x, r.raw_y, int(r.touched)))
    _write_csv(tmp_path / "touches.csv", rows)
    calib = tmp_path / "rig.json"
    assert main(["touch", "--readings", str(tmp_path / "touches.csv"), "-c", str(calib)]) == 0
    out = capsys.readouterr().out
    assert "touch map: cubic (degree 3) from 25 points" in out
    assert "touch section written to" in out
    assert read_sections(calib)["touch"].degree == 3  # a partial file: only the touch section


def test_the_command_refuses_untouched_readings_in_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _write_csv(tmp_path / "dead.csv", [(x, y, 3, 1, 0) for x, y in grid_points(0.1, 0.1, 3)
                                       for _ in range(10)])
    code = main(["touch", "--readings", str(tmp_path / "dead.csv"), "-c",
                 str(tmp_path / "rig.json")])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert "the panel reported 0 touches" in err and "\n" not in err
    assert not (tmp_path / "rig.json").exists()


@pytest.mark.hil
def test_the_panel_is_calibrated_over_the_link_from_the_simulated_device() -> None:
    import time

    from ballplate.calibration.touch_cli import collect_over_link
    from ballplate.simulated.device_sim import start_device_sim

    points = grid_points(REACH_M, REACH_M, 4)
    with start_device_sim(extra_args=["--touch-panel", "rig-touch"]) as dev:
        todo = iter(points)

        def place_ball(prompt: str) -> str:
            x, y = next(todo)
            assert f"x = {x * 1e3:+.1f} mm" in prompt
            dev.drop_ball(x, y, 0.0, 0.0, 0.0)  # the level plate: it rests where it lands
            time.sleep(0.3)
            return ""

        touches = collect_over_link(dev.device_path, points, place_ball, read_s=0.4)
    fit = fit_touch(touches, FULL)
    assert fit.calibration.degree == 3 and fit.calibration.residual_max_m < 1.5e-3
    g = np.linspace(-REACH_M, REACH_M, 21)
    xs, ys = (a.ravel() for a in np.meshgrid(g, g))
    err = _errors_m(fit.calibration, xs, ys)
    assert err[np.hypot(xs, ys) <= 0.03].max() < 1e-3 and err.max() < 3e-3
