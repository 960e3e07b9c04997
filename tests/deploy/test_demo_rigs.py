"""``ballplate-demo --rig``: the demo on another rig's simulated device (moab: three servos, a
round plate, the camera below), paired ball for ball with the same rig in pure simulation."""

from __future__ import annotations

import pytest

from ballplate.deploy.policy import PolicyMismatchError
from ballplate.deploy.telemetry import load_telemetry
from ballplate.rigs import load_rig
from ballplate.simulated.demo import DemoConfig, run_demo
from ballplate.simulated.demo.starts import demo_starts


def test_the_demo_refuses_the_shipped_policy_on_moab_and_says_what_runs(tmp_path) -> None:
    with pytest.raises(PolicyMismatchError, match=r"on --rig moab use --policy lqr, pid or "
                                                  r"moab-pid, or a policy trained with --rig moab"):
        run_demo(DemoConfig(rig="moab", out_dir=str(tmp_path)), progress=False)


def test_the_starts_are_the_rigs_scenario_sets() -> None:
    moab = load_rig("moab")
    starts = demo_starts(DemoConfig(rig="moab", episodes=4), moab)
    assert starts.config.physics.plate_half_size_m == pytest.approx(moab.plate.size_m)
    edge = [s.options["ball_xy_m"] for s in starts.scenarios if s.edge]
    # edge starts in the outer quarter of the round plate's radius
    assert edge and all(0.75 * moab.plate.size_m <= (x * x + y * y) ** 0.5 <= moab.plate.size_m
                        for x, y in edge)
    rig = demo_starts(DemoConfig(episodes=4), load_rig("rig"))
    assert rig == demo_starts(DemoConfig(episodes=4))


@pytest.mark.hil
@pytest.mark.slow
def test_lqr_balances_balls_on_the_simulated_moab_as_in_simulation(tmp_path) -> None:
    summary = run_demo(DemoConfig(rig="moab", controller="lqr", episodes=3, episode_s=4.0,
                                  out_dir=str(tmp_path)), progress=False)
    assert summary["rig"] == "moab" and summary["device_error"] is None
    loop = sum(e["success"] for e in summary["episode_results"])
    sim = sum(e["success"] for e in summary["sim_episode_results"])
    assert sim >= 1 and abs(loop - sim) <= 1
    cols = load_telemetry(tmp_path / "telemetry.csv")
    for i in (1, 2, 3):  # three servos commanded, and not all alike once the ball moves
        assert f"servo{i}_deg" in cols
    assert (abs(cols["servo1_deg"] - cols["servo3_deg"]) > 0.1).any()
