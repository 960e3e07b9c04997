"""Assembling a deploy session: policy, observation builder, camera, link, loop, outputs.

``ballplate-deploy`` (a real plate) and ``ballplate-demo`` (the simulated device) both build their
loop here, so the demo exercises exactly the code a rig runs.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields, replace
from pathlib import Path

from ballplate.calibration.file import Calibration
from ballplate.controllers import ControlContract, contract_for_rig, make_controller
from ballplate.deploy.loop import Controller
from ballplate.deploy.policy import OnnxPolicy, PolicyMismatchError, default_policy_path
from ballplate.deploy.supervisor import SafetyConfig
from ballplate.estimator import EstimatorConfig
from ballplate.observation import ObservationBuilder

__all__ = ["PolicySpec", "check_contract", "check_policy_rig", "load_policy", "make_builder",
           "safety_config"]

CLASSICAL = ("pid", "lqr", "moab-pid")

DEFAULT_RIG = "rig"
"""The rig a policy without rig metadata was made for (every policy before rigs existed)."""


@dataclass
class PolicySpec:
    """A controller with the observation contract it was made for."""

    name: str
    """What the user asked for: 'default', a path, 'pid' or 'lqr'."""
    controller: Controller
    """Object with ``reset()`` and ``act(obs)``."""
    period_s: float
    """Control period the controller expects (seconds)."""
    estimator: EstimatorConfig
    """Estimator settings of the observation contract."""
    assumed_latency_s: float
    """Exposure-to-estimator latency the estimator dates measurements back by (seconds)."""
    velocity_limit_mps: float
    """Velocity clip of the observation (m/s)."""
    rolling_factor: float
    """Translational share of gravity for the ball (3/5 hollow, 5/7 solid)."""
    tilt_limit_rad: float
    """Largest commanded tilt the controller was made for (radians)."""
    action_bound_rad: float
    """Largest tilt change per step (radians)."""
    metadata: dict[str, str]
    """The ONNX model's metadata (empty for classical controllers)."""


def _estimator_from_json(text: str, where: str) -> EstimatorConfig:
    try:
        raw = json.loads(text)
        known = {f.name for f in fields(EstimatorConfig)}
        return EstimatorConfig(**{k: v for k, v in raw.items() if k in known})
    except (TypeError, ValueError, AttributeError) as exc:
        raise PolicyMismatchError(f"{where}: metadata 'estimator' is not a valid estimator "
                                  f"configuration ({exc})") from exc


def _rig(rig: object) -> object:
    from ballplate.rigs import Rig, RigError, load_rig

    if rig is None or isinstance(rig, Rig):
        return rig
    try:
        return load_rig(str(rig))
    except RigError as exc:
        raise PolicyMismatchError(str(exc)) from exc


def _shipped_policy(rig: object) -> Path:
    """The policy shipped for ``rig`` (``deploy/policies/NAME.onnx``) where there is one, else
    ``default.onnx`` (made for ``rig``: on another rig the rig check then refuses it)."""
    name = getattr(rig, "name", None)
    if isinstance(name, str) and name not in ("rig", "default"):
        try:
            own = default_policy_path(name)
        except ValueError:  # a rig file: no shipped policy
            own = None
        if own is not None and own.is_file():
            return own
    return default_policy_path()


def check_policy_rig(meta: dict[str, str], rig: object, where: str) -> None:
    """Refuse a policy made for another rig: its metadata's ``rig_hash`` (a policy without one
    was made for the ``rig`` rig) against ``rig``'s :meth:`~ballplate.rigs.Rig.content_hash`.

    Raises:
        PolicyMismatchError: one line naming both rigs.
    """
    from ballplate.rigs import load_rig

    made_name = meta.get("rig_name", DEFAULT_RIG)
    made_hash = meta.get("rig_hash") or load_rig(DEFAULT_RIG).content_hash()
    digest = rig.content_hash()  # type: ignore[attr-defined]
    if made_hash != digest:
        name = rig.name  # type: ignore[attr-defined]
        raise PolicyMismatchError(f"{where}: the policy was made for rig {made_name!r} "
                                  f"({made_hash}), not rig {name!r} ({digest}); use a policy "
                                  f"trained with --rig {name}")


def load_policy(spec: str, period_s: float | None = None,
                rig: object = DEFAULT_RIG) -> PolicySpec:
    """Load 'default', an ONNX path, or 'pid'/'lqr'/'moab-pid' (at ``period_s``, default the
    rig's control period) for ``rig`` (a :class:`ballplate.rigs.Rig`, a built-in rig's name or
    a rig file; default the ``rig`` rig; None: no rig check).

    An ONNX policy made for another rig is refused (:func:`check_policy_rig`). Classical
    controllers take the observation contract of the rig (for ``rig``, the ``rig`` preset's,
    :class:`~ballplate.controllers.ControlContract`'s defaults); they import
    ``ballplate.controllers`` (numpy and scipy only) when asked for.

    Raises:
        PolicyError: the policy cannot be loaded or does not fit (PolicyMismatchError for
            another rig's, one line).
    """
    target = _rig(rig)
    if spec in CLASSICAL:
        default_hash = _rig(DEFAULT_RIG).content_hash()  # type: ignore[attr-defined]
        if target is None or target.content_hash() == default_hash:  # type: ignore[attr-defined]
            period = 0.02 if period_s is None else float(period_s)
            contract = ControlContract(control_hz=1.0 / period)
        else:
            contract = contract_for_rig(target)
            if period_s is not None:
                contract = replace(contract, control_hz=1.0 / float(period_s))
            period = 1.0 / contract.control_hz
        return PolicySpec(spec, make_controller(spec, contract), period, contract.estimator,
                          contract.assumed_latency_s, contract.velocity_limit_mps,
                          contract.rolling_factor, contract.tilt_limit_rad,
                          contract.action_bound_rad, {})
    path = _shipped_policy(target) if spec == "default" else Path(spec)
    policy = OnnxPolicy(path)
    meta = policy.metadata
    if target is not None:
        check_policy_rig(meta, target, str(path))
    if period_s is not None and not math.isclose(period_s, policy.control_period_s,
                                                  rel_tol=1e-6):
        raise PolicyMismatchError(f"{path}: the policy was trained for a control period of "
                                  f"{policy.control_period_s} s, not {period_s} s; leave the "
                                  f"period out to use the policy's own")
    for key in ("estimator", "assumed_latency_s", "velocity_limit_mps", "tilt_limit_rad",
                "rolling_factor"):
        if key not in meta:
            raise PolicyMismatchError(f"{path}: metadata lacks {key!r}; re-export the policy "
                                      f"with this version of ballplate-export")
    try:
        numbers = [float(meta[k]) for k in ("assumed_latency_s", "velocity_limit_mps",
                                           "rolling_factor", "tilt_limit_rad")]
    except ValueError as exc:
        raise PolicyMismatchError(f"{path}: metadata holds a non-number ({exc}); re-export the "
                                  f"policy with ballplate-export") from exc
    return check_contract(PolicySpec(
        spec, policy, policy.control_period_s, _estimator_from_json(meta["estimator"], str(path)),
        numbers[0], numbers[1], numbers[2], numbers[3], policy.action_bound_rad, meta), str(path))


_CONTRACT_RANGES = {
    "period_s": (1e-3, 1.0, "s"), "assumed_latency_s": (0.0, 1.0, "s"),
    "velocity_limit_mps": (1e-3, 100.0, "m/s"), "rolling_factor": (0.1, 1.0, ""),
    "tilt_limit_rad": (1e-3, math.radians(45), "rad"),
    "action_bound_rad": (1e-4, math.radians(45), "rad")}


def check_contract(spec: PolicySpec, where: str) -> PolicySpec:
    """Refuse a policy whose observation contract no rig can run (period 0 or NaN, a NaN bound,
    a tilt limit past 45°): the one check deploy, the demo and ``ballplate-eval`` share.

    Raises:
        PolicyMismatchError: naming the field, its value and the allowed range.
    """
    for name, (lo, hi, unit) in _CONTRACT_RANGES.items():
        value = getattr(spec, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
            raise PolicyMismatchError(f"{where}: {name} is {value!r}, which no rig can run "
                                      f"(allowed {lo:g}..{hi:g} {unit}); re-export the policy "
                                      f"with ballplate-export")
    return spec


def make_builder(policy: PolicySpec, calibration: Calibration) -> ObservationBuilder:
    """The observation builder of the policy's contract, for the calibrated ball."""
    return ObservationBuilder(calibration.plate.ball_radius_m, policy.estimator,
                              policy.velocity_limit_mps, policy.rolling_factor)


def safety_config(policy: PolicySpec, tilt_limit_rad: float | None = None) -> SafetyConfig:
    """Supervisor limits: the policy's tilt limit unless a tighter one is given."""
    limit = policy.tilt_limit_rad if tilt_limit_rad is None else min(tilt_limit_rad,
                                                                    policy.tilt_limit_rad)
    return SafetyConfig(tilt_limit_rad=limit, action_bound_rad=policy.action_bound_rad,
                        slew_limit_radps=policy.action_bound_rad / policy.period_s)
