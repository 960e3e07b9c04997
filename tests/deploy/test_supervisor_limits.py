"""The safety supervisor keeps the commanded tilt inside its limits whatever the policy says."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ballplate.deploy.supervisor import Mode, SafetyConfig, SafetySupervisor

PERIOD_S = 0.02


def make(**kw: float) -> SafetySupervisor:
    return SafetySupervisor(SafetyConfig(**kw), PERIOD_S)


actions = st.lists(
    st.tuples(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just(0.05)),
              st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just(-0.05))),
    min_size=1, max_size=60)


@given(actions)
@settings(max_examples=200, deadline=None)
def test_tilt_never_exceeds_limit_or_slew(seq: list[tuple[float, float]]) -> None:
    cfg = SafetyConfig(tilt_limit_rad=0.2, slew_limit_radps=3.0)
    sup = SafetySupervisor(cfg, PERIOD_S)
    prev = np.zeros(2)
    for a in seq:
        d = sup.step(np.array(a), ball_visible=True, link_ok=True)
        tilt = np.array(d.tilt_rad)
        assert np.all(np.isfinite(tilt))
        assert np.all(np.abs(tilt) <= cfg.tilt_limit_rad + 1e-12)
        assert np.all(np.abs(tilt - prev) <= cfg.slew_limit_radps * PERIOD_S + 1e-12)
        prev = tilt


def test_nan_action_is_rejected_and_holds_tilt() -> None:
    sup = make()
    sup.step(np.array([0.05, -0.05]), True, True)
    before = sup.tilt_rad
    d = sup.step(np.array([math.nan, 0.01]), True, True)
    assert d.nan_rejected
    assert d.tilt_rad == before
    assert sup.nan_rejections == 1


def test_ball_lost_levels_after_grace_cycles_at_bounded_rate() -> None:
    cfg = SafetyConfig(ball_lost_cycles=3, level_rate_radps=0.5)
    sup = SafetySupervisor(cfg, PERIOD_S)
    for _ in range(4):
        sup.step(np.array([0.05, 0.05]), True, True)
    tilt0 = np.array(sup.tilt_rad)
    modes = [sup.step(np.array([0.1, 0.1]), False, True) for _ in range(3)]
    assert all(m.mode is Mode.ACTIVE for m in modes)  # grace period: still the policy's
    held = np.array(sup.tilt_rad)
    d = sup.step(np.array([0.1, 0.1]), False, True)
    assert d.mode is Mode.LEVEL_BALL_LOST
    assert np.all(np.abs(np.array(d.tilt_rad) - held) <= 0.5 * PERIOD_S + 1e-12)
    assert np.all(np.abs(d.tilt_rad) < np.abs(held))
    for _ in range(200):
        d = sup.step(None, False, True)
    assert d.tilt_rad == (0.0, 0.0)
    assert np.all(tilt0 > 0)


def test_link_loss_and_stop_level_the_plate() -> None:
    sup = make()
    for _ in range(5):
        sup.step(np.array([0.05, -0.05]), True, True)
    assert sup.step(np.array([0.05, 0.05]), True, False).mode is Mode.LEVEL_LINK_LOST
    for _ in range(100):
        d = sup.step(None, True, True, stopping=True)
    assert d.mode is Mode.LEVEL_STOP
    assert d.tilt_rad == (0.0, 0.0)


@pytest.mark.parametrize("field,value", [("tilt_limit_rad", -0.1), ("slew_limit_radps", math.nan),
                                         ("tilt_limit_rad", 1.2), ("ball_lost_cycles", 0)])
def test_bad_config_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        SafetyConfig(**{field: value})
