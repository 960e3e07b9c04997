"""The LQR of ``ballplate.sim.controllers`` as a torch function of observation contract v2, and
the gate of a learned residual on top of it.

A residual policy acts ``a = LQR(s) + g(s) · r(s)``: ``LQR(s)`` is exactly the action of
:class:`ballplate.sim.controllers.LQRController` (same gain, rate limit and tilt limit), computed
from the 12-value observation of ``ballplate.deploy.observation.ObservationMemory`` (which carries
the previous command and the LQR's integral, the LQR's only memory); ``r(s)`` is the learned
residual, bounded by ``residual_bound_rad``; ``g(s) = min(1, (d / gate_radius)² + (|v| /
gate_speed)²)`` fades the residual out as the ball comes to rest at the centre (d: distance,
|v|: speed, plate frame), so a ball at rest is held by the LQR alone and the learning only has
to add what the LQR does not do well: catching fast balls near the edge and hard starts.

Everything here is a plain torch expression, so the exported ONNX graph computes the whole
policy (LQR included) from the observation; nothing outside the graph but the observation
memory is needed at deploy time.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import nn

__all__ = ["LQRBase", "ResidualSpec", "lqr_spec"]


@dataclass(frozen=True)
class ResidualSpec:
    """What a residual policy's base and gate are (stored in checkpoints and ONNX metadata)."""

    gain: tuple[float, ...]
    """LQR state-feedback gain K for the state ``[p, v, c(k-2), c(k-1), ∫p]`` (a = −K s)."""
    rate_limit_rad: float
    """The LQR's own largest tilt change per step."""
    tilt_limit_rad: float
    """Largest commanded tilt."""
    integral_zone_m: float
    """The LQR's conditional-integration zone (the memory integrates within it)."""
    integral_limit_ms: float
    """Clamp of the integral (metre-seconds)."""
    residual_bound_rad: float
    """Largest residual per axis and step (radians)."""
    gate_radius_m: float
    """Residual gate: full residual beyond this distance from the centre."""
    gate_speed_mps: float
    """Residual gate: full residual beyond this ball speed."""
    mode: str = "residual"
    """``residual`` (LQR + gate · residual) or ``blend`` (LQR + gate · (policy − LQR))."""

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (JSON-ready)."""
        out = asdict(self)
        out["gain"] = list(self.gain)
        return out

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> ResidualSpec:
        """Inverse of :meth:`to_dict`."""
        return cls(**{**values, "gain": tuple(float(g) for g in values["gain"])})


def lqr_spec(preset: str, residual_bound_rad: float, gate_radius_m: float,
             gate_speed_mps: float, mode: str = "residual") -> ResidualSpec:
    """The residual spec on top of ``make_controller("lqr", preset)``.

    Raises:
        ValueError: the preset's LQR is not the two-step-delay model this base implements.
    """
    from ballplate.sim.controllers import make_controller

    lqr = make_controller("lqr", preset=preset)
    c = lqr.config
    if c.delay_steps != 2 or c.integral_std_ms <= 0 or c.start_hold_s > 0:
        raise ValueError(f"the LQR base needs delay_steps 2, integral action and no start hold; "
                         f"preset {preset!r} has delay_steps {c.delay_steps}, integral_std_ms "
                         f"{c.integral_std_ms}, start_hold_s {c.start_hold_s}")
    return ResidualSpec(gain=tuple(float(k) for k in lqr.K),
                        rate_limit_rad=min(c.rate_limit_rad, c.action_bound_rad),
                        tilt_limit_rad=c.tilt_limit_rad, integral_zone_m=c.integral_zone_m,
                        integral_limit_ms=c.integral_limit_ms,
                        residual_bound_rad=float(residual_bound_rad),
                        gate_radius_m=float(gate_radius_m), gate_speed_mps=float(gate_speed_mps),
                        mode=mode)


class LQRBase(nn.Module):
    """``forward(obs12) -> (lqr_action [..., 2], gate [..., 1])`` (radians; gate in [0, 1])."""

    def __init__(self, spec: ResidualSpec) -> None:
        super().__init__()
        self.spec = spec
        self.register_buffer("gain", torch.tensor(spec.gain, dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        s = self.spec
        wx, wy, wz, ux, uy, uz, tx, ty, ptx, pty, ix, iy = obs.unbind(-1)
        cx, sx, cy, sy = torch.cos(tx), torch.sin(tx), torch.cos(ty), torch.sin(ty)
        # Back into the plate frame: R^T with R = Rx(θx) Ry(θy) (deploy.observation.plate_state).
        x = cy * wx + sx * sy * wy - cx * sy * wz
        y = cx * wy + sx * wz
        vx = cy * ux + sx * sy * uy - cx * sy * uz
        vy = cx * uy + sx * uz
        k = self.gain
        bound, limit = s.rate_limit_rad, s.tilt_limit_rad
        # Axis x: command θy; axis y: command −θx (p̈ = +k g c on both).
        ax = -(k[0] * x + k[1] * vx + k[2] * pty + k[3] * ty + k[4] * ix)
        ay = -(k[0] * y + k[1] * vy - k[2] * ptx - k[3] * tx + k[4] * iy)
        ax = (ty + ax.clamp(-bound, bound)).clamp(-limit, limit) - ty
        ay = (-tx + ay.clamp(-bound, bound)).clamp(-limit, limit) + tx
        lqr = torch.stack([-ay, ax], dim=-1)
        gate = ((x * x + y * y) / s.gate_radius_m**2
                + (vx * vx + vy * vy) / s.gate_speed_mps**2).clamp(max=1.0)
        return lqr, gate.unsqueeze(-1)
