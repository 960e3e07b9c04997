"""A picture of a rig: the plate and its mechanism from above and from the side, the servo arms
at the level plate and at full tilt. Drawn on a ``matplotlib.figure.Figure`` (never pyplot, the
global backend stays the user's) and saved atomically."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ballplate import atomic
from ballplate.rigs.check import RigReport, arm_segments
from ballplate.rigs.kinematics import Kinematics, kinematics, tilt_rotation
from ballplate.rigs.schema import Rig, ThreeServoMechanism

__all__ = ["rig_figure", "save_rig_figure"]

_LEVEL = "#1f4e9c"
_TILT = "#d9622b"


def _arms(rig: Rig, kin: Kinematics, tx: float, ty: float) -> list[np.ndarray]:
    """Each arm's polyline (servo axis, horn-rod joint, plate joint) in the world frame with its
    origin at the level plate's top-surface centre (metres)."""
    arms = arm_segments(kin, tx, ty)
    if arms is None:
        return []
    mech = rig.mechanism
    shift = np.zeros(3)
    if isinstance(mech, ThreeServoMechanism):
        shift = np.array([0.0, 0.0, -(mech.nominal_height_m + mech.surface_above_joints_m)])
    return [np.array(a) + shift for a in arms]


def _plate_outline(rig: Rig, kin: Kinematics, tx: float, ty: float) -> np.ndarray:
    """The plate's top-surface outline (N×3, world frame, metres)."""
    p = rig.plate
    if p.shape == "round":
        a = np.linspace(0, 2 * math.pi, 97)
        pts = np.column_stack([p.size_m * np.cos(a), p.size_m * np.sin(a), np.zeros_like(a)])
    else:
        s = p.size_m
        pts = np.array([[s, s, 0], [-s, s, 0], [-s, -s, 0], [s, -s, 0], [s, s, 0]], float)
    mech = rig.mechanism
    if isinstance(mech, ThreeServoMechanism):
        _, x, y, yaw = kin.joints(tx, ty)  # type: ignore[attr-defined]
        rot = tilt_rotation(tx, ty, yaw)
        above = np.array([0.0, 0.0, mech.surface_above_joints_m])
        # The pose keeps the nominal height: the joints' plane centre is where it is at level.
        centre = np.array([x, y, 0.0]) - above + rot @ above
        return (rot @ pts.T).T + centre
    c = np.array([0.0, 0.0, getattr(mech, "pivot_height_m", 0.0)])
    return (tilt_rotation(tx, ty) @ (pts - c).T).T + c


def rig_figure(rig: Rig, report: RigReport):  # noqa: ANN201 - matplotlib Figure
    """The figure of a checked rig (a ``matplotlib.figure.Figure``)."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    kin = kinematics(rig.mechanism, rig.servos)
    tilt = min(rig.control.tilt_limit_rad, report.reach_rad)
    fig = Figure(figsize=(11, 5.8), layout="constrained")
    top, side = fig.subplots(1, 2)
    mm = 1000.0

    # Top view: the level plate, its markers, the arms at level and at full tilt about x.
    outline = _plate_outline(rig, kin, 0.0, 0.0) * mm
    top.plot(outline[:, 0], outline[:, 1], color="0.3", lw=1.5, label="plate (level)")
    lost = rig.plate.ball_lost_beyond_m * mm  # type: ignore[operator]
    if rig.plate.shape == "round":
        a = np.linspace(0, 2 * math.pi, 97)
        top.plot(lost * np.cos(a), lost * np.sin(a), ":", color="0.5", lw=1, label="ball lost")
    else:
        top.plot([lost, -lost, -lost, lost, lost], [lost, lost, -lost, -lost, lost], ":",
                 color="0.5", lw=1, label="ball lost")
    for m in rig.plate.markers:
        x, y = m.center_m
        s = m.size_m
        top.add_patch(Rectangle(((x - s / 2) * mm, (y - s / 2) * mm), s * mm, s * mm,
                                color="k", alpha=0.7))
        top.annotate(str(m.id), (x * mm, y * mm), color="w", ha="center", va="center",
                     fontsize=7)
    level_arms = _arms(rig, kin, 0.0, 0.0)
    tilt_arms = _arms(rig, kin, tilt, 0.0)
    for i, arm in enumerate(level_arms):
        top.plot(arm[:, 0] * mm, arm[:, 1] * mm, "-o", color=_LEVEL, ms=3,
                 label="arms (level)" if i == 0 else None)
        top.annotate(f"servo {i + 1}", (arm[0, 0] * mm, arm[0, 1] * mm),
                     textcoords="offset points", xytext=(4, -10), fontsize=8, color=_LEVEL)
    for i, arm in enumerate(tilt_arms):
        top.plot(arm[:, 0] * mm, arm[:, 1] * mm, "--", color=_TILT, lw=1,
                 label=f"arms (θx = {math.degrees(tilt):.1f}°)" if i == 0 else None)
    if not level_arms:  # a direct gimbal: the servo shafts are the tilt axes
        r = rig.plate.size_m * mm * 1.1
        top.plot([-r, r], [0, 0], "-", color=_LEVEL, lw=2, label="servo 1 axis (θx)")
        top.plot([0, 0], [-r, r], "-", color=_TILT, lw=2, label="servo 2 axis (θy)")
    top.set_aspect("equal")
    top.set_xlabel("x (mm)")
    top.set_ylabel("y (mm)")
    top.set_title("from above")
    top.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, fontsize=7)
    top.grid(alpha=0.3)

    # Side view, looking along -x: the plate and arms at level and tilted by θx (y-z plane).
    for tx, colour, style, label in ((0.0, _LEVEL, "-", "level"),
                                     (tilt, _TILT, "--", f"θx = {math.degrees(tilt):.1f}°"),
                                     (-tilt, _TILT, ":", f"θx = {-math.degrees(tilt):.1f}°")):
        outline = _plate_outline(rig, kin, tx, 0.0) * mm
        side.plot(outline[:, 1], outline[:, 2], style, color=colour, lw=2,
                  label=f"plate, {label}")
        for arm in _arms(rig, kin, tx, 0.0):
            side.plot(arm[:, 1] * mm, arm[:, 2] * mm, style, color=colour, lw=1, marker="o",
                      ms=3)
    if not level_arms:
        pivot = getattr(rig.mechanism, "pivot_height_m", 0.0) * mm
        side.plot([0], [pivot], "k+", ms=10, label="gimbal pivot")
    sensor = rig.sensor
    mount = getattr(sensor, "mount", "below")
    label = (f"camera {mount} ({sensor.rate_hz:g} Hz)" if sensor.kind == "camera"
             else f"touch panel on the plate ({sensor.rate_hz:g} readings/s)")
    side.annotate(label, xy=(0.02, 0.95 if mount == "above" else 0.04),
                  xycoords="axes fraction", fontsize=8)
    side.set_aspect("equal")
    side.set_xlabel("y (mm)")
    side.set_ylabel("z (mm)")
    side.set_title("from the side (along x)")
    side.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, fontsize=7)
    side.grid(alpha=0.3)
    fig.suptitle(f"{rig.name}: {rig.plate.shape} plate, {rig.mechanism.kind}; tilt limit "
                 f"{math.degrees(rig.control.tilt_limit_rad):.1f}°, reach "
                 f"{math.degrees(report.reach_rad):.1f}° (hash {report.content_hash})",
                 fontsize=10)
    return fig


def save_rig_figure(rig: Rig, report: RigReport, path: str | os.PathLike[str]) -> Path:
    """Draw :func:`rig_figure` and write it to ``path`` atomically (PNG by its suffix).

    Raises:
        OSError: the file cannot be written.
    """
    return atomic.save_figure_atomic(rig_figure(rig, report), path)
