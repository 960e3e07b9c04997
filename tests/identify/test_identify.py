"""System identification: the excitation, the fitting model, bad telemetry, and the fit
against hidden truths on the simulated device (``-m hil``, real time)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ballplate.identify.cli import main
from ballplate.identify.excite import ExcitationConfig, ExcitationController
from ballplate.identify.fit import fit_run, fitted_document, load_run, servo_response
from tests.identify._runs import write_run


def test_servo_model_is_the_simulators_joint() -> None:
    pytest.importorskip("pybullet")
    from ballplate.sim.physics import PhysicsParams, PlatePhysics

    dt = 1 / 240
    grid = np.arange(0.0, 0.4, dt)
    cmd_t = np.array([-1.0, 0.05, 0.15, 0.22])
    cmd = np.array([0.0, 0.2, -0.15, 0.05])
    gain, offset, delay, speed = 0.95, 0.01, 0.0125, 3.5
    physics = PlatePhysics(PhysicsParams(joint_max_speed_radps=speed))
    try:
        physics.reset((0.0, 0.0), 0.0, tilt_rad=(0.0, offset))
        true = []
        for t in grid:
            c = cmd[np.searchsorted(cmd_t, t - delay, side="right") - 1]
            physics.set_tilt(0.0, gain * c + offset)
            physics.step(1)
            true.append(physics.tilt()[1])
    finally:
        physics.close()
    # The model steps after each physics step's target; its change is spread over one step.
    model = servo_response(grid + dt, cmd_t, cmd, gain, offset, delay + dt / 2, speed)
    assert np.max(np.abs(model - np.array(true))) < 0.004  # within one step's slew
    assert np.sqrt(np.mean((model - np.array(true)) ** 2)) < 0.0015


def test_excitation_keeps_the_ball_on_the_plate_and_plays_every_probe() -> None:
    pytest.importorskip("pybullet")
    from ballplate.identify.excite import excitation_policy
    from ballplate.sim.env import BallPlateEnv

    policy = excitation_policy(0.02)
    clock = {"t": 0.0}
    controller = ExcitationController(policy.controller, ExcitationConfig.quick(), 0.02,
                                      policy.action_bound_rad, policy.tilt_limit_rad,
                                      clock=lambda: clock["t"])
    env = BallPlateEnv(preset="nominal", action_bound_rad=0.25, episode_s=120.0)
    try:
        obs, info = env.reset(seed=1, options={"ball_xy_m": (0.0, 0.0),
                                               "ball_velocity_mps": (0.0, 0.0)})
        commands = []
        for _ in range(6000):
            clock["t"] += 0.02
            obs, _, terminated, _, info = env.step(controller.act(obs))
            commands.append(info["commanded_tilt_rad"])
            assert not terminated, f"ball lost during {controller.phase}"
            if controller.finished:
                break
    finally:
        env.close()
    assert controller.finished and controller.failure is None
    assert len(controller.probes_done) == len(controller.probes)
    commands = np.array(commands)
    assert np.max(np.abs(commands)) <= 0.25 + 1e-9
    assert np.max(np.abs(commands[:, 0])) > 0.15 and np.max(np.abs(commands[:, 1])) > 0.15


# ------------------------------------------------------------------------- bad telemetry
@pytest.mark.parametrize(("kwargs", "message"), [
    ({"completed": False}, "ball was lost"),
    ({"lost_at": 700}, "ball was lost"),
    ({"cycles": 200}, "too short"),
    ({"excite": False}, "no excitation"),
    ({"drop_column": "u_m"}, "lacks the columns"),
])
def test_bad_telemetry_gets_one_line_saying_what_to_redo(tmp_path, capsys, kwargs,
                                                         message) -> None:
    run = write_run(tmp_path / "run", **kwargs)
    out = tmp_path / "fitted.json"
    assert main(["fit", str(run), "-o", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err
    assert "re-run" in err or "redo" in err or "record one" in err
    assert not out.exists()


def test_a_policy_run_or_an_empty_folder_is_not_an_identification_run(tmp_path, capsys) -> None:
    run = write_run(tmp_path / "run")
    (run / "excitation.json").unlink()
    assert main(["fit", str(run), "--no-progress"]) == 2
    assert "not an identification run" in capsys.readouterr().err
    assert main(["fit", str(tmp_path / "nothing"), "--no-progress"]) == 2
    assert "not a folder" in capsys.readouterr().err


def test_truth_file_errors_name_the_problem(tmp_path) -> None:
    pytest.importorskip("pybullet")
    from ballplate.simulated.excite import load_truth_file

    bad = tmp_path / "t.json"
    bad.write_text('{"servo_gains": [1, 1]}')
    with pytest.raises(ValueError, match="servo_gains"):
        load_truth_file(bad)
    bad.write_text("[1, 2")
    with pytest.raises(ValueError, match="not JSON"):
        load_truth_file(bad)


# ------------------------------------------------------------------------- the fit feeds sim
def _fitted_file(path: Path) -> Path:
    from ballplate.sim.config import RandomizationConfig
    from ballplate.simulated.excite import device_truth

    physics = device_truth({"servo_gain": [0.9, 1.1], "servo_speed_radps": 5.5}).to_dict()
    start = set(RandomizationConfig._START_FIELDS)
    ranges = {k: v for k, v in RandomizationConfig().to_dict().items() if k not in start}
    ranges["servo_gain"] = [0.88, 1.12]
    ranges["servo_speed_radps"] = [5.3, 5.7]
    path.write_text(json.dumps({"schema": "ballplate-fitted-plate", "schema_version": 1,
                                "physics": physics, "ranges": ranges}))
    return path


def test_env_params_give_train_and_eval_the_identified_plate(tmp_path) -> None:
    pytest.importorskip("pybullet")
    from ballplate.identify.fitted import fitted_config, fitted_physics
    from ballplate.sim.scenarios import make_scenarios
    from ballplate.training.evaluate import main as eval_main
    from ballplate.training.train import main as train_main

    fitted = _fitted_file(tmp_path / "fitted.json")
    config = fitted_config(fitted)
    assert config.randomization.servo_speed_radps == (5.3, 5.7)
    nominal = make_scenarios("nominal", 2, 0, config=config,
                             nominal_params=fitted_physics(fitted))
    assert nominal.scenarios[0].options["params"]["servo_gain"] == [0.9, 1.1]
    randomized = make_scenarios("randomized", 5, 0, config=config)
    speeds = [s.options["params"]["servo_speed_radps"] for s in randomized.scenarios]
    assert all(5.3 <= v <= 5.7 for v in speeds)
    assert eval_main(["--controller", "lqr", "--scenarios", "nominal", "--episodes", "1",
                      "--env-params", str(fitted), "--out", str(tmp_path / "e"),
                      "--no-progress", "--no-figures"]) == 0
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema": "something-else"}')
    assert eval_main(["--controller", "lqr", "--env-params", str(bad),
                      "--out", str(tmp_path / "e2"), "--no-progress"]) == 2
    assert train_main(["--env-params", str(bad), "--runs-dir", str(tmp_path / "r")]) == 2


# ------------------------------------------------------------------------- hidden truths
TRUTHS = [
    # Far from the rig preset's centre in gain, offset, speed and latency.
    {"servo_gain": [0.953, 1.046], "mount_offset_rad": [0.009, -0.008],
     "servo_offset_rad": [0.007, -0.006], "servo_speed_radps": 3.2,
     "observation_latency_s": 0.057, "camera_hz": 45.0, "action_delay_s": 0.02,
     "rolling_resistance": 0.007},
    {"servo_gain": [1.04, 0.96], "mount_offset_rad": [-0.006, 0.004],
     "servo_offset_rad": [0.002, 0.009], "servo_speed_radps": 5.6,
     "observation_latency_s": 0.025, "camera_hz": 50.0, "action_delay_s": 0.008,
     "rolling_resistance": 0.002},
]


@pytest.mark.hil
@pytest.mark.slow
@pytest.mark.parametrize("truth", TRUTHS, ids=["slow-servo-high-latency", "fast-servo"])
def test_fit_finds_a_hidden_truth_on_the_simulated_device(tmp_path, truth) -> None:
    from ballplate.identify.excite import ExcitationError
    from ballplate.simulated.excite import demo_excitation

    run = tmp_path / "run"
    try:
        demo_excitation(run, truth)
    except ExcitationError:
        # A loaded machine can stall the loop long enough to lose the ball: the abort is
        # the specified behaviour; the identification is tried once more.
        demo_excitation(tmp_path / "run2", truth)
        run = tmp_path / "run2"
    doc = fitted_document(fit_run(load_run(run)), run)
    e = doc["estimates"]
    gain = np.array(e["effective_gain"]["value"])
    assert np.all(np.abs(gain / (0.6 * np.array(truth["servo_gain"])) - 1) <= 0.05), e
    offset = np.array(e["effective_offset_rad"]["value"])
    true_offset = np.add(truth["mount_offset_rad"], truth["servo_offset_rad"])
    assert np.all(np.abs(offset - true_offset) <= 0.002), e
    assert abs(e["servo_speed_radps"]["value"] / truth["servo_speed_radps"] - 1) <= 0.15, e
    assert abs(e["camera_latency_s"]["value"] - truth["observation_latency_s"]) <= 0.005, e
    # The fitted plate predicts held-out paths far better than the preset's centre.
    assert doc["fit"]["heldout_rms_mm"] < 0.5 * doc["fit"]["preset_rms_mm"]
    # ... and is a plate the simulator accepts.
    from ballplate.sim.config import EpisodeParams

    EpisodeParams(**{k: tuple(v) if isinstance(v, list) else v
                     for k, v in doc["physics"].items()})
    if truth is TRUTHS[0]:
        # The same run as a rig without markers sees it: everything from the ball alone.
        meta_path = run / "excitation.json"
        meta = json.loads(meta_path.read_text())
        meta_path.write_text(json.dumps({**meta, "markers": False}))
        ball = fitted_document(fit_run(load_run(run)), run)
        assert ball["identified_from"] == "ball"
        b = ball["estimates"]
        gain = np.array(b["effective_gain"]["value"])
        assert np.all(np.abs(gain / (0.6 * np.array(truth["servo_gain"])) - 1) <= 0.05), b
        offset = np.array(b["effective_offset_rad"]["value"])
        assert np.all(np.abs(offset - true_offset) <= 0.002), b
        assert abs(b["servo_speed_radps"]["value"] / truth["servo_speed_radps"] - 1) <= 0.15, b
