"""PID and LQR balance the ball on the nominal scenarios; they do not need PyBullet."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from ballplate.controllers import LQRConfig, lqr_gain, lqr_model, make_controller
from ballplate.sim.evaluate import evaluate


@pytest.mark.parametrize("name", ["pid", "lqr"])
def test_controller_balances_nominal_starts(name: str) -> None:
    result = evaluate(make_controller(name), "nominal", episodes=6, seed=1, progress=False)
    assert result.drop_rate == 0.0
    assert result.success_rate == 1.0
    assert result.steady_rms_m < 0.005


def test_zero_action_drops_or_drifts() -> None:
    """The test above can fail: doing nothing does not succeed on the same scenarios."""

    class Idle:
        def reset(self) -> None:
            pass

        def act(self, obs: np.ndarray) -> np.ndarray:
            return np.zeros(2)

    result = evaluate(Idle(), "nominal", episodes=6, seed=1, progress=False)
    assert result.success_rate < 0.5


def test_lqr_closed_loop_is_stable() -> None:
    config = LQRConfig()
    A, B = lqr_model(config)
    K = lqr_gain(config)
    assert np.all(np.abs(np.linalg.eigvals(A - B @ K)) < 1.0)


def test_controllers_act_within_the_bound() -> None:
    obs = np.array([0.1, -0.1, 0.02, 0.5, -0.5, 0.0, 0.0, 0.0], dtype=np.float32)
    for name in ("pid", "lqr"):
        c = make_controller(name)
        c.reset()
        a = c.act(obs)
        assert a.shape == (2,) and np.all(np.abs(a) <= 0.1 + 1e-9)
        # Ball at +x moving +x: tilt θy negative; ball at −y moving −y: θx negative.
        assert a[1] < 0 and a[0] < 0


def test_controllers_import_without_pybullet() -> None:
    code = ("import sys; import ballplate.controllers; "
            "assert 'pybullet' not in sys.modules, 'pybullet imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_riccati_iteration_matches_scipy() -> None:
    from scipy.linalg import solve_discrete_are

    from ballplate.controllers import riccati_iteration

    config = LQRConfig(delay_steps=3)
    A, B = lqr_model(config)
    Q = np.diag(np.linspace(1.0, 100.0, A.shape[0]))
    R = np.array([[50.0]])
    P = riccati_iteration(A, B, Q, R)
    np.testing.assert_allclose(P, solve_discrete_are(A, B, Q, R), rtol=1e-6)


def test_lqr_works_without_scipy() -> None:
    code = ("import sys; sys.modules['scipy'] = None; sys.modules['scipy.linalg'] = None\n"
            "import numpy as np\n"
            "from ballplate.controllers import LQRController\n"
            "c = LQRController(); c.reset()\n"
            "a = c.act(np.array([0.05, 0, 0.02, 0, 0, 0, 0, 0], dtype=np.float32))\n"
            "assert a[1] < 0, a\n"
            "assert 'pybullet' not in sys.modules\n")
    subprocess.run([sys.executable, "-c", code], check=True)
