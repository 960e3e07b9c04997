"""The deploy loop on a touch panel (``--sensor touch``): the panel's readings over the servo
link from the simulated device's simulated panel, the estimator fed at their rate, the ball
balanced; a panel that falls silent or is unplugged mid-run levels the plate, is reported, and
the loop recovers when it reports again."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from ballplate.calibration.file import default_calibration
from ballplate.deploy.cli import main as deploy_main
from ballplate.deploy.link import SupervisedLink
from ballplate.deploy.runtime import load_policy
from ballplate.deploy.session import DeploySession
from ballplate.deploy.telemetry import load_telemetry
from ballplate.deploy.touch import TouchLocator, TouchSource
from ballplate.firmware_protocol.client import LinkConfig
from ballplate.simulated.demo.config import DemoConfig
from ballplate.simulated.demo.run import _touch_calibration
from ballplate.simulated.demo.truth import WorldTruth
from ballplate.simulated.device_sim import start_device_sim
from ballplate.simulated.world_state import WorldStateReader

pytestmark = pytest.mark.hil


def _phase(rows: dict[str, np.ndarray], t0: float, t1: float) -> dict[str, np.ndarray]:
    keep = (rows["t_s"] >= t0) & (rows["t_s"] < t1)
    return {k: v[keep] for k, v in rows.items()}


def test_the_panel_balances_the_ball_and_a_silent_or_unplugged_panel_levels_the_plate(
        tmp_path: Path) -> None:
    calibration = default_calibration().with_section(touch=_touch_calibration(DemoConfig()))
    policy = load_policy("lqr")
    marks: dict[str, float] = {}
    world_path = tmp_path / "world.bin"
    with start_device_sim(world_state_path=world_path,
                          extra_args=["--touch-panel", "rig-touch"]) as dev:
        world = WorldTruth(WorldStateReader(str(world_path)).read)

        def truth() -> tuple[float, float] | None:
            world.read()
            return world.ball_xy()

        link = SupervisedLink(dev.device_path, config=LinkConfig(
            watchdog_ms=500, rearm_after_failsafe=True, touch_rate_hz=200))
        source = TouchSource(link)
        session = DeploySession(policy, calibration, source, link,  # type: ignore[arg-type]
                                tmp_path / "run", truth=truth,
                                locator=TouchLocator.from_calibration(calibration))
        schedule = [(4.0, "silent"), (5.5, "ok"), (7.0, "unplugged"), (8.5, "ok")]
        t_start = time.monotonic()

        def on_cycle(_result: object) -> None:
            if schedule and time.monotonic() - t_start >= schedule[0][0]:
                _, fault = schedule.pop(0)
                marks[f"{fault}{len(marks)}"] = time.monotonic()
                dev.panel_fault(fault)

        with session:
            dev.drop_ball(0.06, -0.04, 0.0, 0.0, 0.005)
            session.run(10.0, on_cycle=on_cycle)
            marks["end"] = time.monotonic()
            status = dev.status()
        summary = session.summary
    assert summary is not None
    rows = load_telemetry(tmp_path / "run" / "telemetry.csv")
    t = list(marks.values())
    settled = _phase(rows, t[0] - 1.0, t[0])
    err = np.hypot(settled["u_m"] - settled["true_u_m"], settled["v_m"] - settled["true_v_m"])
    assert np.nanmedian(err) < 2e-3  # the calibrated panel against the truth
    assert np.nanmax(np.hypot(settled["true_u_m"], settled["true_v_m"])) < 0.03  # balanced
    for i in (0, 2):  # silent, then unplugged: the ball counts as lost and the plate levels
        fault = _phase(rows, t[i], t[i + 1])
        assert (fault["mode"] == "level_ball_lost").any(), i
        assert max(abs(fault["tilt_x_rad"][-1]), abs(fault["tilt_y_rad"][-1])) < 0.02, i
        back = _phase(rows, t[i + 1] + 0.7, t[i + 2])  # the panel reports again: recovered
        assert (back["ball_found"] == 1).any() and (back["mode"] == "active").any(), i
    assert summary["touch_silences"] >= 1 and summary["touch_restarts"] >= 1
    assert 150 < summary["touch_rate_hz"] < 250
    assert not math.isnan(status["t_s"])


def test_deploy_without_a_touch_section_is_one_line(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    code = deploy_main(["--sensor", "touch", "--port", "/dev/null", "--calibration", "sim",
                        "--policy", "lqr", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert "the calibration has no touch section" in err and "\n" not in err
