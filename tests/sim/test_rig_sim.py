"""The simulator on any rig: the rig rig is today's configuration, round plates, three servos
(their dynamics and the plate pose by forward kinematics), scenario sets that scale with the
plate, the moab-task set, moab-pid, and refusing a controller made for another rig."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from ballplate import sim
from ballplate.controllers import MoabPIDConfig, MoabPIDController, RigMismatchError
from ballplate.observation import OBS_DIM
from ballplate.rigs import load_rig, rig_kinematics
from ballplate.sim.env import BallPlateEnv
from ballplate.sim.evaluate import EvaluationError, evaluate
from ballplate.sim.presets import config_for_rig, make_config, preset_controller
from ballplate.sim.scenarios import brake_feasible, make_scenarios

MOAB_R = 0.1125

# The moab rig with every random servo and level error switched off, so that the plate's pose is
# exactly the forward kinematics of the servo angles.
EXACT = {"mount_offset_rad": [0.0, 0.0], "servo_gain": [1.0, 1.0], "servo_offset_rad": [0.0, 0.0],
         "action_delay_s": 0.0}


def test_the_rig_rig_is_todays_rig_preset_exactly() -> None:
    built = config_for_rig(load_rig("rig"))
    assert built == make_config("rig")
    # The hash main printed before rigs existed (commit 0081360): every rig table keeps it.
    assert built.config_hash() == make_config("rig").config_hash() == "8714bc91227f"
    assert built.rig is None and "rig" not in built.to_dict()
    assert make_config(rig="rig") == make_config("rig")


def test_presets_keep_their_names_and_rigs_join_them() -> None:
    assert make_config("seed").config_hash() == "c96362a47811"
    assert make_config("nominal").config_hash() == "fda142673a58"
    moab = make_config("moab")
    assert moab.preset == "moab" and moab.three_servo and moab.control_hz == 30.0
    assert moab.tilt_limit_rad == pytest.approx(math.radians(22))
    assert moab.plate_geometry.shape == "round" and moab.physics.plate_half_size_m == MOAB_R
    # The camera's fixed rate, and whole degrees at the servo.
    assert moab.randomization.camera_hz == (30.0, 30.0)
    assert moab.randomization.servo_quantum_rad == (math.radians(1),) * 2
    with pytest.raises(ValueError, match="unknown preset 'nope'"):
        make_config("nope")


def _roll_off(preset: str, xy: tuple[float, float], velocity: tuple[float, float]
              ) -> list[tuple[float, bool, float]]:
    """(distance, terminated, max(|x|, |y|)) per step of a level plate with the ball rolling
    outwards."""
    env = BallPlateEnv(preset=preset)
    try:
        env.reset(seed=0, options={"ball_xy_m": xy, "ball_velocity_mps": velocity,
                                   "params": {**EXACT, "drop_height_m": 0.0}})
        out = []
        for _ in range(200):
            _, _, terminated, _, info = env.step(np.zeros(2))
            x, y = info["position_plate_m"][:2]
            out.append((info["distance_m"], terminated, max(abs(x), abs(y))))
            if terminated:
                break
        return out
    finally:
        env.close()


def test_a_round_plate_loses_the_ball_past_its_rim_and_not_before() -> None:
    # Along the diagonal: a square plate of this half size would still hold it at 0.1125 m.
    speed = 0.25 / math.sqrt(2)
    path = _roll_off("moab", (0.06, 0.06), (speed, speed))
    assert path[-1][1], "the ball never left the plate"
    lost = load_rig("moab").plate.ball_lost_beyond_m
    assert all(d <= lost for d, t, _ in path if not t) and path[-1][0] > lost
    # The last step before it was lost is near the rim, not somewhere else.
    assert path[-2][0] > lost - 0.02
    # Where it was lost, a square plate of the same half size would still have held it.
    assert path[-1][2] < MOAB_R


def test_three_servo_pose_in_the_sim_is_the_rigs_forward_kinematics() -> None:
    rig = load_rig("moab")
    kin = rig_kinematics(rig)
    env = BallPlateEnv(preset="moab")
    try:
        env.reset(seed=1, options={"ball_xy_m": (0.0, 0.0), "ball_velocity_mps": (0.0, 0.0),
                                   "params": EXACT})
        for _ in range(5):  # command a tilt and let the servos settle on it
            env.step(np.array([0.05, -0.04]))
        for _ in range(15):
            env.step(np.zeros(2))
        state = env.servo_state()
        assert state is not None and state.position_deg == state.held_deg
        pose = kin.plate_pose(np.array(state.position_deg))
        tx, ty = env.true_tilt()
        assert tx == pytest.approx(pose.theta_x_rad, abs=1e-6)
        assert ty == pytest.approx(pose.theta_y_rad, abs=1e-6)
        assert abs(pose.theta_x_rad) > 0.1 and abs(pose.theta_y_rad) > 0.1
        # The plate's height change (tilt axes above their level height) is the FK's.
        lift = env.physics.lift()
        assert lift == pytest.approx(pose.height_m - kin.nominal_height_m, abs=1e-7)
        assert abs(lift) > 1e-4
        # The servo report carries the same pose.
        assert state.pose.height_m == pytest.approx(pose.height_m, abs=1e-9)
    finally:
        env.close()


def test_whole_degree_resolution_shows_in_the_servo_angles() -> None:
    env = BallPlateEnv(preset="moab")
    try:
        env.reset(seed=2, options={"params": EXACT})
        fractional = []
        for k in range(40):
            env.step(np.array([0.013 * math.sin(k / 3), 0.011 * math.cos(k / 4)]))
            state = env.servo_state()
            assert all(v == round(v) for v in state.held_deg), state.held_deg
            fractional.append(any(v != round(v) for v in state.commanded_deg))
        assert all(fractional)  # the device's own commands were not whole
        for _ in range(15):
            env.step(np.zeros(2))
        assert all(v == round(v) for v in env.servo_state().position_deg)
    finally:
        env.close()


def test_scenario_sets_scale_with_the_plate() -> None:
    for name, lo, hi in (("edge", 0.75, 0.95), ("randomized", 0.0, 0.8)):
        moab = make_scenarios(name, 60, seed=3, preset="moab")
        radii = [math.hypot(*s.options["ball_xy_m"]) / MOAB_R for s in moab]
        assert lo <= min(radii) and max(radii) <= hi
        assert max(radii) > hi - 0.1
    # The square rig's edge band is today's: max(|x|, |y|) in the outer quarter of 0.15 m.
    rig = make_scenarios("edge", 60, seed=3, preset="rig")
    ext = [max(abs(v) for v in s.options["ball_xy_m"]) / 0.15 for s in rig]
    assert min(ext) >= 0.75 and max(ext) <= 0.95
    assert max(math.hypot(*s.options["ball_xy_m"]) for s in rig) > 0.15  # corners: square


def test_the_moab_task_set_is_the_lesson() -> None:
    task = make_scenarios("moab-task", 100, seed=0, preset="moab")
    assert task.config.rig.plate.ball_lost_beyond_m == pytest.approx(0.9 * MOAB_R)
    xy = np.array([s.options["ball_xy_m"] for s in task])
    v = np.array([s.options["ball_velocity_mps"] for s in task])
    tilt = np.array([s.options["tilt_rad"] for s in task])
    radius = np.array([s.options["params"]["ball_radius_m"] for s in task])
    assert np.abs(xy).max() <= 0.6 * MOAB_R and np.abs(xy).max() > 0.5 * MOAB_R
    assert np.abs(v).max() <= 0.4 and np.abs(v).max() > 0.35
    assert np.abs(tilt).max() <= 0.2 * math.radians(22) + 1e-12
    assert radius.min() >= 0.8 * 0.02 and radius.max() <= 1.2 * 0.02
    assert radius.max() - radius.min() > 0.005
    # Replays: the env takes the pre-tilt and reports it.
    env = BallPlateEnv(config=task.config)
    try:
        _, info = env.reset(seed=task.scenarios[0].seed, options=task.scenarios[0].options)
        assert info["start"]["tilt_rad"] == pytest.approx(task.scenarios[0].options["tilt_rad"])
    finally:
        env.close()


def test_the_braking_oracle_runs_on_a_round_three_servo_plate() -> None:
    edge = make_scenarios("edge", 6, seed=0, preset="moab")
    verdicts = [brake_feasible(s, edge.config) for s in edge]
    assert any(verdicts)  # some of the edge starts are savable, on the round plate


def test_moab_pid_is_moabians_formula_step_by_step() -> None:
    c = MoabPIDController(MoabPIDConfig(control_hz=30.0, action_bound_rad=1.0,
                                        velocity="difference"))
    # By hand, moabian's pid_controller on sw/env.py's state, the sums including this step's
    # position; the difference starts from the first position seen (no first-frame kick).
    pitch, roll = c.angles_deg(0.01, -0.02)
    assert pitch == pytest.approx(75 * 0.01 + 0.5 * 0.01)
    assert roll == pytest.approx(75 * -0.02 + 0.5 * -0.02)
    pitch, roll = c.angles_deg(0.012, -0.019)
    assert pitch == pytest.approx(75 * 0.012 + 0.5 * 0.022 + 45 * (0.002 * 30))
    assert roll == pytest.approx(75 * -0.019 + 0.5 * -0.039 + 45 * (0.001 * 30))
    pitch, _ = c.angles_deg(0.5, 0.0)
    assert pitch == 22.0  # clipped to max_angle
    # As an action, with the observation's velocity (the default): θx = roll, θy = -pitch,
    # from the level plate.
    c = MoabPIDController(MoabPIDConfig(control_hz=30.0, action_bound_rad=1.0))
    obs = np.zeros(OBS_DIM, dtype=np.float32)
    obs[0], obs[1], obs[3], obs[4] = 0.004, 0.002, 0.05, -0.03
    action = c.act(obs)
    pitch = 75 * 0.004 + 0.5 * 0.004 + 45 * 0.05
    roll = 75 * 0.002 + 0.5 * 0.002 + 45 * -0.03
    assert action == pytest.approx([math.radians(roll), -math.radians(pitch)], abs=1e-6)
    with pytest.raises(ValueError, match="velocity must be 'estimate' or 'difference'"):
        MoabPIDConfig(velocity="kalman")


def test_a_controller_made_for_another_rig_is_refused() -> None:
    lqr = preset_controller("lqr", "rig")
    moab_set = make_scenarios("nominal", 1, seed=0, preset="moab")
    with pytest.raises(EvaluationError, match="made for rig 'rig'.*not rig 'moab'") as err:
        evaluate(lqr, moab_set, progress=False)
    assert "\n" not in str(err.value)
    # Its own rig passes, and the nominal preset is the rig rig.
    ok = evaluate(lqr, make_scenarios("nominal", 1, seed=0, preset="nominal"), progress=False)
    assert ok.episodes == 1
    moab_lqr = preset_controller("lqr", "moab")
    assert moab_lqr.made_for[0] == "moab"
    assert moab_lqr.config.control_hz == 30.0
    from ballplate.controllers import check_controller_rig

    with pytest.raises(RigMismatchError):
        check_controller_rig(moab_lqr, "rig", load_rig("rig").content_hash())


def test_check_env_on_the_moab_rig() -> None:
    with warnings.catch_warnings():
        # gym.make asks for the human render mode's default; headless here.
        warnings.filterwarnings("ignore", message="render_mode='human' but no display")
        env = gym.make(sim.ENV_ID, preset="moab")
        try:
            check_env(env.unwrapped)
        finally:
            env.close()


def _rollout(seed: int) -> np.ndarray:
    env = BallPlateEnv(preset="moab")
    try:
        obs, _ = env.reset(seed=seed)
        rows = [obs]
        rng = np.random.default_rng(7)
        for _ in range(60):
            obs, reward, terminated, truncated, info = env.step(
                rng.uniform(-0.05, 0.05, size=2).astype(np.float32))
            rows.append(np.concatenate([obs, [reward], info["position_plate_m"],
                                        env.servo_state().position_deg]))
            if terminated or truncated:
                break
        return np.concatenate([np.ravel(r) for r in rows])
    finally:
        env.close()


def test_same_seed_same_rollout_on_the_moab_rig() -> None:
    a, b = _rollout(11), _rollout(11)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, _rollout(12))


def test_a_moab_config_hash_covers_the_rig() -> None:
    moab = make_config("moab")
    other = replace(moab, rig=replace(moab.rig, ball=replace(moab.rig.ball, mass_kg=0.003)))
    assert moab.config_hash() != other.config_hash()


def test_a_touch_panel_rig_trains_with_the_panels_rates_noise_and_dropouts() -> None:
    # Issue 25: --rig rig-touch is the training option that puts the panel's rates and noise in
    # the randomisation (its [randomization] is the panel preset); the scene is today's.
    import numpy as np

    from ballplate.rigs import load_rig
    from ballplate.sim.env import BallPlateEnv
    from ballplate.sim.presets import config_for_rig, make_config
    from ballplate.sim.randomization import TOUCH_PANEL_RANGES

    config = config_for_rig(load_rig("rig-touch"))
    ranges = config.randomization
    assert config.rig is None  # a square two-servo plate: today's scene
    assert ranges.camera_hz[0] >= 100 > make_config("rig").randomization.camera_hz[1]
    for name, value in TOUCH_PANEL_RANGES.items():
        assert getattr(ranges, name) == tuple(value), name
    env = BallPlateEnv(config=config)
    try:
        obs, _ = env.reset(seed=0)
        for _ in range(20):
            obs, *_ = env.step(np.zeros(2))
        assert np.all(np.isfinite(obs))
    finally:
        env.close()
