"""The LQR of ``ballplate.controllers`` as a torch function of observation contract v2, and
the gate of a learned residual on top of it.

A residual policy acts ``a = LQR(s) + g(s) · r(s)``: ``LQR(s)`` is exactly the action of
:class:`ballplate.controllers.LQRController` (same gain, rate limit and tilt limit), computed
from the 12-value observation of ``ballplate.observation.ObservationMemory`` (which carries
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

__all__ = ["LQRBase", "ResidualSpec", "blend_from_onnx", "lqr_spec", "main"]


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
    """The residual spec on top of ``preset_controller("lqr", preset)``.

    Raises:
        ValueError: the preset's LQR is not the two-step-delay model this base implements.
    """
    from ballplate.sim.presets import preset_controller

    lqr = preset_controller("lqr", preset=preset)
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


def blend_from_onnx(onnx_path: str, gate_radius_m: float, gate_speed_mps: float,
                    preset: str = "rig") -> dict[str, Any]:
    """A blend checkpoint (``policy`` + ``actor``) around the actor of an exported contract-v1
    policy: its weights are kept, the first layer reads the 12 values with zero weight on the
    four new ones, so away from rest it acts exactly as the exported policy.

    Raises:
        ValueError: the model is not a contract-v1 two-hidden-layer actor.
    """
    import json

    import onnx
    from onnx import numpy_helper

    from ballplate.observation import CONTRACT_V2, OBS2_NAMES, OBS2_UNITS
    from ballplate.training.sac import Actor

    model = onnx.load(onnx_path)
    meta = {p.key: p.value for p in model.metadata_props}
    if meta.get("obs_contract", "ballplate-obs/1") != "ballplate-obs/1":
        raise ValueError(f"{onnx_path} is not a contract-v1 policy")
    weights = {i.name: torch.from_numpy(numpy_helper.to_array(i).copy())
               for i in model.graph.initializer}
    matrices = [w for name, w in weights.items() if name.startswith("onnx::MatMul")]
    biases = [weights[f"actor.net.{k}.bias"] for k in (0, 2, 4)]
    if len(matrices) != 3:
        raise ValueError(f"{onnx_path}: expected three weight matrices, found {len(matrices)}")
    spec = lqr_spec(preset, float(meta["action_bound_rad"]), gate_radius_m, gate_speed_mps,
                    mode="blend")
    tilt = float(meta["tilt_limit_rad"])
    scale = torch.cat([weights["actor.obs_scale"],
                       torch.tensor([tilt, tilt, spec.integral_limit_ms, spec.integral_limit_ms])])
    hidden = tuple(int(m.shape[1]) for m in matrices[:-1])
    learned = float(meta["action_bound_rad"])
    actor = Actor(12, 2, hidden, scale, learned, mirror_symmetric=True, base=LQRBase(spec),
                  output_bound=max(learned, spec.rate_limit_rad), blend=True)
    with torch.no_grad():
        layers = [m for m in actor.net if isinstance(m, nn.Linear)]
        first = torch.zeros_like(layers[0].weight)
        first[:, :8] = matrices[0].T
        layers[0].weight.copy_(first)
        for layer, w, b in zip(layers, [first.T, *matrices[1:]], biases, strict=True):
            layer.weight.copy_(w.T)
            layer.bias.copy_(b)
    from ballplate.observation import ObservationMemory

    memory = ObservationMemory(float(meta["control_period_s"]), spec.integral_zone_m,
                               spec.integral_limit_ms, tilt)
    policy = {
        "obs_contract": CONTRACT_V2, "obs_memory": memory.settings, "residual": spec.to_dict(),
        "obs_dim": 12, "action_dim": 2, "hidden_sizes": list(hidden),
        "obs_scale": scale.tolist(), "mirror_symmetric": True,
        "action_bound_rad": actor.output_bound, "learned_bound_rad": learned,
        "control_period_s": float(meta["control_period_s"]),
        "obs_names": list(OBS2_NAMES), "obs_units": list(OBS2_UNITS),
        "env_id": "ballplate/BallPlate-v0", "env_preset": meta["env_preset"],
        "env_kwargs": meta["env_kwargs"], "randomization_hash": meta["randomization_hash"],
        "env_config_hash": meta["env_config_hash"], "estimator": meta["estimator"],
        "assumed_latency_s": float(meta["assumed_latency_s"]),
        "tilt_limit_rad": tilt, "velocity_limit_mps": float(meta["velocity_limit_mps"]),
        "rolling_factor": float(meta["rolling_factor"]),
        "seed": int(json.loads(meta["train_seed"])),
        "env_step": int(json.loads(meta["train_env_steps"])), "updates": 0,
        "train_wall_s": json.loads(meta["train_wall_s"]) if "train_wall_s" in meta else None,
        "blended_from": {"path": str(onnx_path), "git_commit": meta.get("git_commit")},
    }
    return {"actor": actor.state_dict(), "policy": policy}


def main(argv: list[str] | None = None) -> int:
    """``python -m ballplate.training.residual POLICY.onnx -o BLEND.pth``: wrap an exported
    contract-v1 policy into the LQR blend (then ``ballplate-export BLEND.pth -o X.onnx``; exit
    codes: 0 done, 2 bad input, 130 interrupted)."""
    from ballplate.command import run_command

    return run_command("python -m ballplate.training.residual", lambda: _run(argv))


def _run(argv: list[str] | None) -> int:
    import argparse

    from ballplate.command import UsageError, bounded_float
    from ballplate.training.checkpoint import save_checkpoint

    parser = argparse.ArgumentParser(prog="python -m ballplate.training.residual",
                                     description=main.__doc__.splitlines()[0])
    parser.add_argument("policy", help="an exported contract-v1 .onnx policy")
    parser.add_argument("-o", "--output", required=True, help="blend checkpoint (.pth) to write")
    parser.add_argument("--gate-radius-m", type=bounded_float(0.0, lo_open=True), default=0.03,
                        help="the learned policy hands over to the LQR inside this distance "
                             "from the centre (default: 0.03)")
    parser.add_argument("--gate-speed-mps", type=bounded_float(0.0, lo_open=True), default=0.15,
                        help="... and below this ball speed (default: 0.15)")
    parser.add_argument("--train-wall-s", type=bounded_float(0.0), default=None,
                        help="training wall time of the wrapped policy (for the metadata)")
    args = parser.parse_args(argv)
    try:
        payload = blend_from_onnx(args.policy, args.gate_radius_m, args.gate_speed_mps)
    except (OSError, ValueError, KeyError) as exc:
        raise UsageError(f"{args.policy}: {exc}") from exc
    if args.train_wall_s is not None:
        payload["policy"]["train_wall_s"] = args.train_wall_s
    save_checkpoint(args.output, payload)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
