"""Hardware in the loop: the real deploy loop against the simulated device, across a process
boundary, over a real pseudo-terminal, with the real protocol and the real tracker on rendered
frames. These run in real time (about 4 minutes together); select them with ``-m hil``.
"""

from __future__ import annotations

import numpy as np
import pytest

from ballplate.deploy.telemetry import load_telemetry
from ballplate.simulated.avr import missing_tools
from ballplate.simulated.demo import DemoConfig, run_demo

pytestmark = [pytest.mark.hil, pytest.mark.slow]

_MISSING = missing_tools()
# Both simulated devices: the Python port of the firmware's logic, and the firmware ELF on a
# simulated ATmega328P (skipped, naming the packages, without the AVR toolchain and simavr).
DEVICES = pytest.mark.parametrize("device", [
    "python", pytest.param("avr", marks=pytest.mark.skipif(_MISSING is not None,
                                                           reason=_MISSING or ""))])


@DEVICES
def test_default_policy_keeps_ball_on_plate_for_20_s_in_9_of_10_trials(tmp_path,
                                                                      device: str) -> None:
    # Randomised trials: balls dropped at random places across the plate with random speeds
    # (the `nominal` set's starts). Edge starts, of which the oracle says 17 % cannot be saved
    # at all, are measured in the evaluation and the demo, not asserted here.
    summary = run_demo(DemoConfig(controller="default", episodes=10, episode_s=20.0,
                                  scenarios="nominal", seed=7, out_dir=str(tmp_path),
                                  compare_sim=False, device=device), progress=False)
    kept = [not e["dropped"] for e in summary["episode_results"]]
    assert len(kept) == 10
    assert sum(kept) >= 9, summary["episode_results"]
    # The loop really ran on the tracker's measurements, not on anything else.
    assert summary["ball_detected_fraction"] > 0.9


@DEVICES
def test_loop_recovers_from_corruption_stall_and_reset(tmp_path, device: str) -> None:
    summary = run_demo(DemoConfig(controller="default", episodes=2, episode_s=10.0,
                                  scenarios="nominal", seed=3, out_dir=str(tmp_path),
                                  corrupt_rate=0.01, stall_at_s=5.0, stall_for_s=0.2,
                                  reset_at_s=16.0, compare_sim=False, device=device),
                       progress=False)
    cols = load_telemetry(tmp_path / "telemetry.csv")
    modes = cols["mode"].astype(str)
    counters = summary["device"]["counters"]
    # The faults really happened on the device side.
    assert counters["flipped_bytes"] > 0
    assert counters["stalls"] == 1 and counters["resets"] == 1
    # The host noticed: corrupted frames were dropped, the reset was recovered from.
    assert summary["link_errors"] > 0
    assert summary["reconnects"] >= 1
    # During the outages the supervisor levelled the plate: the commanded tilt only shrinks.
    outage = np.flatnonzero(modes == "level_link_lost")
    assert outage.size > 0
    tilt = np.hypot(cols["tilt_x_rad"], cols["tilt_y_rad"])
    runs = np.split(outage, np.flatnonzero(np.diff(outage) > 1) + 1)
    for run in runs:
        assert np.all(np.diff(tilt[run]) <= 1e-9)
    # ... and afterwards control resumed and both balls stayed on the plate.
    after = np.arange(outage[-1] + 1, modes.size)
    assert np.any(modes[after] == "active")
    assert not any(e["dropped"] for e in summary["episode_results"]), summary["episode_results"]


@DEVICES
def test_demo_starts_each_ball_like_the_simulator_and_pairs_it_with_its_sim_run(
        tmp_path, device: str) -> None:
    # Dropped start (the default, as the simulator's honest start): the ball is let go at once
    # and the loop first sees it a camera latency and a frame later.
    summary = run_demo(DemoConfig(controller="default", episodes=2, episode_s=3.0,
                                  scenarios="mixed", seed=0, out_dir=str(tmp_path),
                                  device=device), progress=False)
    assert DemoConfig().start == "dropped"
    for ball in summary["episode_results"]:
        assert ball["first_seen_s"] is not None and ball["first_seen_s"] > 0
        assert ball["released_after_s"] == 0.0
    # The same starts in pure simulation, ball by ball, in the same order.
    sim = summary["sim_episode_results"]
    assert [(b["index"], b["edge"]) for b in sim] == [
        (b["index"], b["edge"]) for b in summary["episode_results"]]
    assert sum(summary["paired"].values()) == 2
    assert summary["sim_success_rate"] == sum(b["success"] for b in sim) / 2
