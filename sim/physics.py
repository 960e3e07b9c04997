"""The PyBullet scene: a square plate on two revolute joints in series and a ball.

World frame: origin at the centre of the plate's top surface at rest, z up. The outer joint turns
about the world x axis (θx), the inner one about the tilted y axis (θy), both through the centre of
the top surface, so a plate-frame point ``p`` is ``R @ p`` in the world with
``R = Rx(θx) @ Ry(θy)`` (:func:`ballplate.observation.plate_rotation`).

The joints are position-controlled with a speed limit, which is what a hobby servo does: it
slews towards its target at its rated speed. The ball is a sphere whose inertia is set explicitly
(a thin shell for a ping-pong ball, a solid sphere for steel), because PyBullet's own default
inertia for a sphere is always the solid one.

Bullet combines the contact properties of two bodies (friction ``f1 * f2``, restitution
``e1 * e2``, rolling and spinning friction ``r1 * f2 + r2 * f1``; ``btManifoldResult``). The plate
gets friction 1, restitution 1 and no rolling or spinning friction, so the combined contact has
exactly the ball's values and each ball parameter means what its name says.

Bodies are built with ``createMultiBody`` (no URDF file on disk), and :meth:`PlatePhysics.configure`
changes parameters between episodes without reconnecting, rebuilding a body only when its shape
changes.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from dataclasses import dataclass, field, fields, replace

import numpy as np

from ballplate.observation import GRAVITY_MPS2, plate_rotation
from ballplate.validation import check_field_types

__all__ = ["BallState", "PhysicsError", "PhysicsParams", "PlateGeometry", "PlatePhysics",
           "display_available"]


class PhysicsError(RuntimeError):
    """The physics scene could not be built or used (PyBullet missing, closed scene)."""


@dataclass(frozen=True)
class PhysicsParams:
    """Physical parameters of one plate-and-ball scene (defaults: a 0.30 m rig, ping-pong ball)."""

    plate_half_size_m: float = 0.15
    """Half the side of the square plate (metres)."""
    plate_thickness_m: float = 0.005
    """Plate thickness (metres); the top surface is at the joint axes."""
    plate_mass_kg: float = 0.3
    """Plate mass (kg); with the servo torque it sets how stiffly the joints track."""
    ball_radius_m: float = 0.02
    """Ball radius (metres); 0.02 for a 40 mm ping-pong ball."""
    ball_mass_kg: float = 0.0027
    """Ball mass (kg); 2.7 g for a ping-pong ball (ITTF), 0.0327 kg for a 20 mm steel ball."""
    ball_hollow: bool = True
    """True for a thin shell (I = 2/3 m r², ping-pong), False for a solid sphere (I = 2/5 m r²)."""
    lateral_friction: float = 0.5
    """Coulomb friction coefficient between ball and plate."""
    rolling_friction: float = 5e-5
    """Bullet rolling friction (metres: torque = this × normal force); c_rr × radius."""
    spinning_friction: float = 1e-4
    """Bullet spinning friction about the contact normal (metres)."""
    restitution: float = 0.8
    """Coefficient of restitution of ball on plate (0 = no bounce, 1 = elastic)."""
    mount_offset_rad: tuple[float, float] = (0.0, 0.0)
    """Plate tilt (θx, θy) with the joints commanded to zero: how far off level it is mounted."""
    joint_max_speed_radps: float = 4.0
    """Largest joint speed (rad/s): the servo's slew rate seen at the plate."""
    joint_max_torque_nm: float = 20.0
    """Largest joint torque (N·m); high enough that the speed limit, not torque, dominates."""
    joint_position_gain: float = 0.3
    """Bullet position-control gain (dimensionless, per physics step)."""
    physics_hz: float = 240.0
    """Physics steps per second."""
    gravity_mps2: float = GRAVITY_MPS2
    """Gravitational acceleration (m/s²)."""
    solver_iterations: int = 50
    """Bullet constraint solver iterations per step."""

    def __post_init__(self) -> None:
        check_field_types(self)
        positive = ("plate_half_size_m", "plate_thickness_m", "plate_mass_kg", "ball_radius_m",
                    "ball_mass_kg", "joint_max_speed_radps", "joint_max_torque_nm",
                    "joint_position_gain", "physics_hz", "gravity_mps2")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"PhysicsParams.{name} must be a positive finite number, "
                                 f"got {value!r}")
        for name in ("lateral_friction", "rolling_friction", "spinning_friction"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"PhysicsParams.{name} must be a finite number >= 0, "
                                 f"got {value!r}")
        if not (math.isfinite(self.restitution) and 0.0 <= self.restitution <= 1.0):
            raise ValueError(f"PhysicsParams.restitution must lie in [0, 1], "
                             f"got {self.restitution!r}")
        offset = tuple(float(v) for v in self.mount_offset_rad)
        if len(offset) != 2 or not all(math.isfinite(v) and abs(v) < 0.5 for v in offset):
            raise ValueError(f"PhysicsParams.mount_offset_rad must be two finite angles within "
                             f"±0.5 rad, got {self.mount_offset_rad!r}")
        object.__setattr__(self, "mount_offset_rad", offset)
        if self.ball_radius_m >= self.plate_half_size_m:
            raise ValueError(f"PhysicsParams.ball_radius_m ({self.ball_radius_m!r}) must be "
                             f"smaller than plate_half_size_m ({self.plate_half_size_m!r})")
        if self.solver_iterations < 1:
            raise ValueError(f"PhysicsParams.solver_iterations must be >= 1, "
                             f"got {self.solver_iterations!r}")

    @property
    def ball_inertia_kgm2(self) -> float:
        """Moment of inertia of the ball about a diameter (kg·m²)."""
        share = 2.0 / 3.0 if self.ball_hollow else 2.0 / 5.0
        return share * self.ball_mass_kg * self.ball_radius_m**2

    @property
    def rolling_factor(self) -> float:
        """Share of the in-plane gravity that accelerates a ball rolling without slipping."""
        return 1.0 / (1.0 + self.ball_inertia_kgm2 / (self.ball_mass_kg * self.ball_radius_m**2))

    def with_values(self, **changes: object) -> PhysicsParams:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, object]:
        """Plain-data form (JSON-ready)."""
        out: dict[str, object] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out


@dataclass(frozen=True)
class PlateGeometry:
    """What a rig adds to the scene beyond :class:`PhysicsParams` (the default: today's square
    plate on a two-joint gimbal, so a scene built without one is exactly today's).

    ``shape`` "round" builds the plate as a cylinder of radius ``plate_half_size_m`` and loses
    the ball once its centre is further than ``lost_beyond_m`` from the plate's centre (a
    square plate: once ``max(|x|, |y|)`` exceeds it). ``lifts`` (a three-servo mechanism) adds a
    vertical prismatic joint under the gimbal, so the plate's height can follow the forward
    kinematics, and puts the tilt axes ``pivot_below_surface_m`` below the top surface (the
    plane of the rods' ball joints).
    """

    shape: str = "square"
    """"square" or "round"."""
    lost_beyond_m: float | None = None
    """Where the ball counts as lost (metres; None: the plate's half size or radius)."""
    lifts: bool = False
    """True: the plate also moves vertically (three servos)."""
    pivot_below_surface_m: float = 0.0
    """Depth of the tilt axes below the top surface (metres; three servos only)."""

    def __post_init__(self) -> None:
        if self.shape not in ("square", "round"):
            raise ValueError(f"PlateGeometry.shape must be 'square' or 'round', "
                             f"got {self.shape!r}")
        if self.lost_beyond_m is not None and not (math.isfinite(self.lost_beyond_m)
                                                   and self.lost_beyond_m > 0):
            raise ValueError(f"PlateGeometry.lost_beyond_m must be a positive number, "
                             f"got {self.lost_beyond_m!r}")
        if not math.isfinite(self.pivot_below_surface_m) or (
                self.pivot_below_surface_m and not self.lifts):
            raise ValueError("PlateGeometry.pivot_below_surface_m needs lifts=True and a "
                             f"finite depth, got {self.pivot_below_surface_m!r}")

    def lost(self, u: float, v: float, half_size_m: float) -> bool:
        """True when a ball centred at plate-frame ``(u, v)`` is past the edge."""
        r = half_size_m if self.lost_beyond_m is None else self.lost_beyond_m
        if self.shape == "round":
            return u * u + v * v > r * r
        return abs(u) > r or abs(v) > r


SQUARE = PlateGeometry()
"""Today's plate: square, lost past its edge, on a two-joint gimbal."""


@dataclass(slots=True)
class BallState:
    """The ball's true state at one instant."""

    position_world_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Ball centre in the world frame (metres)."""
    velocity_world_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Ball velocity in the world frame (m/s)."""
    position_plate_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Ball centre in the plate frame (metres; z = radius when it rests on the plate)."""
    velocity_plate_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Ball velocity relative to the plate surface, in the plate frame (m/s)."""
    off_plate: bool = False
    """True once the ball centre is outside the plate's square or below its top surface."""
    distance_m: float = 0.0
    """Distance of the ball centre from the plate centre, in the plate plane (metres)."""
    speed_mps: float = 0.0
    """Speed of the ball along the plate (the in-plane part of ``velocity_plate_mps``, m/s)."""


def display_available() -> bool:
    """True when a GUI window can be opened (an X display on Linux; always on other systems)."""
    return not sys.platform.startswith("linux") or bool(os.environ.get("DISPLAY"))


def _import_pybullet():  # noqa: ANN202 - module object
    try:
        import pybullet
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise PhysicsError("the simulator needs PyBullet: install the 'train' extra "
                           "(pip install 'ballplate[train]')") from exc
    return pybullet


class PlatePhysics:
    """A PyBullet scene with the tilting plate and the ball (DIRECT mode, GUI when asked)."""

    def __init__(self, params: PhysicsParams | None = None, gui: bool = False,
                 geometry: PlateGeometry | None = None) -> None:
        self._p = p = _import_pybullet()
        self.params = params or PhysicsParams()
        self.geometry = geometry or SQUARE
        self.gui = gui
        if gui and not display_available():
            # PyBullet's GUI calls exit() when it finds no X server; refuse before that.
            raise PhysicsError("the PyBullet GUI needs a display (DISPLAY is not set); "
                               "use gui=False")
        self._cid = p.connect(p.GUI if gui else p.DIRECT)
        if self._cid < 0:
            raise PhysicsError("PyBullet could not connect (a GUI needs a display)")
        self._plate = -1
        self._ball = -1
        self._sphere_shapes: dict[float, int] = {}
        self._built_plate: tuple[float, float, float] | None = None
        self._built_ball: float | None = None
        lifts = self.geometry.lifts
        # Three servos: joint 0 lifts the gimbal (prismatic z), 1 and 2 tilt the plate.
        self._joints = [1, 2] if lifts else [0, 1]
        self._all_joints = [0, 1, 2] if lifts else [0, 1]
        self._pivot = self.geometry.pivot_below_surface_m
        self._lifted = (0.0, 0.0, 0.0)  # kinematic pose (height, θx, θy) last applied
        self._still = False
        self._closed = False
        self.dt_s = 1.0 / self.params.physics_hz
        self.configure(self.params)

    # ----------------------------------------------------------------- building the scene
    def configure(self, params: PhysicsParams) -> None:
        """Apply new parameters; rebuilds the plate or ball only when its shape changed."""
        self._check_open()
        p, cid = self._p, self._cid
        self.params = params
        self.dt_s = 1.0 / params.physics_hz
        p.setGravity(0.0, 0.0, -params.gravity_mps2, physicsClientId=cid)
        p.setPhysicsEngineParameter(fixedTimeStep=self.dt_s, numSolverIterations=
                                    params.solver_iterations, numSubSteps=0,
                                    physicsClientId=cid)
        plate_key = (params.plate_half_size_m, params.plate_thickness_m, params.plate_mass_kg)
        if plate_key != self._built_plate:
            if self._plate >= 0:
                p.removeBody(self._plate, physicsClientId=cid)
            self._plate = self._build_plate(params)
            self._built_plate = plate_key
        if params.ball_radius_m != self._built_ball:
            if self._ball >= 0:
                p.removeBody(self._ball, physicsClientId=cid)
            # PyBullet never frees a collision shape (removeCollisionShape refuses while the
            # removed body's shape is still referenced), so a radius drawn anew every episode
            # would leak one per reset. Shapes are kept per radius rounded to 10 µm.
            key = round(params.ball_radius_m, 5)
            shape = self._sphere_shapes.get(key)
            if shape is None:
                shape = p.createCollisionShape(p.GEOM_SPHERE, radius=key, physicsClientId=cid)
                self._sphere_shapes[key] = shape
            visual = -1
            if self.gui:
                visual = p.createVisualShape(p.GEOM_SPHERE, radius=params.ball_radius_m,
                                             rgbaColor=[1.0, 0.5, 0.0, 1.0], physicsClientId=cid)
            self._ball = p.createMultiBody(baseMass=params.ball_mass_kg,
                                           baseCollisionShapeIndex=shape,
                                           baseVisualShapeIndex=visual,
                                           basePosition=[0.0, 0.0, 0.2], physicsClientId=cid)
            self._built_ball = params.ball_radius_m
        inertia = params.ball_inertia_kgm2
        p.changeDynamics(self._ball, -1, mass=params.ball_mass_kg,
                         localInertiaDiagonal=[inertia, inertia, inertia],
                         lateralFriction=params.lateral_friction,
                         rollingFriction=params.rolling_friction,
                         spinningFriction=params.spinning_friction,
                         restitution=params.restitution, linearDamping=0.0, angularDamping=0.0,
                         physicsClientId=cid)
        p.changeDynamics(self._plate, self._joints[-1], lateralFriction=1.0, rollingFriction=0.0,
                         spinningFriction=0.0, restitution=1.0, physicsClientId=cid)

    def _build_plate(self, params: PhysicsParams) -> int:
        p, cid = self._p, self._cid
        half, thick = params.plate_half_size_m, params.plate_thickness_m
        # The plate link's frame is at the tilt axes: the top surface, or for three servos the
        # rods' ball joints, ``pivot`` below it.
        top = self._pivot
        round_plate = self.geometry.shape == "round"
        if round_plate:
            # A cylinder's axis is its local z: the round plate's top face at the surface.
            plate_shape = p.createCollisionShape(p.GEOM_CYLINDER, radius=half, height=thick,
                                                 collisionFramePosition=[0.0, 0.0,
                                                                         top - thick / 2],
                                                 physicsClientId=cid)
        else:
            plate_shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[half, half, thick / 2],
                                                 collisionFramePosition=[0.0, 0.0,
                                                                         top - thick / 2],
                                                 physicsClientId=cid)
        plate_visual = -1
        if self.gui:
            extent = ({"radius": half, "length": thick} if round_plate
                      else {"halfExtents": [half, half, thick / 2]})
            plate_visual = p.createVisualShape(p.GEOM_CYLINDER if round_plate else p.GEOM_BOX,
                                               **extent,
                                               visualFramePosition=[0.0, 0.0, top - thick / 2],
                                               rgbaColor=[0.85, 0.85, 0.9, 1.0],
                                               physicsClientId=cid)
        if self.geometry.lifts:
            return self._build_lifting_plate(params, plate_shape, plate_visual)
        # Link 0 is the gimbal ring (no collision shape), link 1 the plate; the inner axis
        # (0, 1, 0) is expressed in the gimbal's frame, so it tilts with θx: R = Rx(θx) Ry(θy).
        body = p.createMultiBody(
            baseMass=0.0, basePosition=[0.0, 0.0, 0.0],
            linkMasses=[0.05, params.plate_mass_kg],
            linkCollisionShapeIndices=[-1, plate_shape],
            linkVisualShapeIndices=[-1, plate_visual],
            linkPositions=[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
            linkOrientations=[[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0]],
            linkInertialFramePositions=[[0.0, 0.0, 0.0], [0.0, 0.0, -thick / 2]],
            linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0]],
            linkParentIndices=[0, 1],
            linkJointTypes=[p.JOINT_REVOLUTE, p.JOINT_REVOLUTE],
            linkJointAxis=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            physicsClientId=cid)
        ring_inertia = 0.05 * half**2 / 2
        p.changeDynamics(body, 0, localInertiaDiagonal=[ring_inertia] * 3, physicsClientId=cid)
        for j in self._joints:
            p.changeDynamics(body, j, linearDamping=0.0, angularDamping=0.0,
                             jointDamping=0.0, physicsClientId=cid)
        return body

    def _build_lifting_plate(self, params: PhysicsParams, plate_shape: int,
                             plate_visual: int) -> int:
        """Three servos: a lift (prismatic z, link 0) whose frame is ``pivot`` below the level
        top surface, the gimbal ring (link 1, θx) and the plate (link 2, θy)."""
        p, cid = self._p, self._cid
        half, thick, s = params.plate_half_size_m, params.plate_thickness_m, self._pivot
        body = p.createMultiBody(
            baseMass=0.0, basePosition=[0.0, 0.0, 0.0],
            linkMasses=[0.05, 0.05, params.plate_mass_kg],
            linkCollisionShapeIndices=[-1, -1, plate_shape],
            linkVisualShapeIndices=[-1, -1, plate_visual],
            linkPositions=[[0.0, 0.0, -s], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
            linkOrientations=[[0.0, 0.0, 0.0, 1.0]] * 3,
            linkInertialFramePositions=[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0],
                                        [0.0, 0.0, s - thick / 2]],
            linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]] * 3,
            linkParentIndices=[0, 1, 2],
            linkJointTypes=[p.JOINT_PRISMATIC, p.JOINT_REVOLUTE, p.JOINT_REVOLUTE],
            linkJointAxis=[[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            physicsClientId=cid)
        ring_inertia = 0.05 * half**2 / 2
        for j in (0, 1):
            p.changeDynamics(body, j, localInertiaDiagonal=[ring_inertia] * 3,
                             physicsClientId=cid)
        for j in self._all_joints:
            p.changeDynamics(body, j, linearDamping=0.0, angularDamping=0.0,
                             jointDamping=0.0, physicsClientId=cid)
        return body

    # ----------------------------------------------------------------- running it
    def reset(self, ball_xy_m: tuple[float, float] | np.ndarray, drop_height_m: float,
              ball_velocity_mps: tuple[float, float] | np.ndarray = (0.0, 0.0),
              tilt_rad: tuple[float, float] | np.ndarray = (0.0, 0.0),
              lift_m: float = 0.0) -> None:
        """Put the plate at ``tilt_rad`` and release the ball above a plate point.

        ``ball_xy_m`` is the plate-frame point above which the ball's lowest point is released,
        ``drop_height_m`` above the surface (0 puts it on the surface). ``ball_velocity_mps`` is
        its initial velocity along the plate's x and y axes; the ball starts spinning as if it
        already rolled at that speed. ``lift_m`` (three servos) raises the plate that far above
        its level height.
        """
        self._check_open()
        p, cid, prm = self._p, self._cid, self.params
        x, y = float(ball_xy_m[0]), float(ball_xy_m[1])
        vx, vy = float(ball_velocity_mps[0]), float(ball_velocity_mps[1])
        if not all(math.isfinite(v) for v in (x, y, vx, vy, drop_height_m, lift_m)):
            raise ValueError(f"reset needs finite values, got ball_xy_m={ball_xy_m!r}, "
                             f"drop_height_m={drop_height_m!r}, "
                             f"ball_velocity_mps={ball_velocity_mps!r}, lift_m={lift_m!r}")
        if drop_height_m < 0:
            raise ValueError(f"drop_height_m must be >= 0, got {drop_height_m!r}")
        qx = float(tilt_rad[0]) + prm.mount_offset_rad[0]
        qy = float(tilt_rad[1]) + prm.mount_offset_rad[1]
        for j, q in zip(self._joints, (qx, qy), strict=True):
            p.resetJointState(self._plate, j, q, 0.0, physicsClientId=cid)
        lifts = self.geometry.lifts
        if lifts:
            p.resetJointState(self._plate, 0, float(lift_m), 0.0, physicsClientId=cid)
            self._lifted = (float(lift_m), float(tilt_rad[0]), float(tilt_rad[1]))
            self._still = False
        self.set_tilt(float(tilt_rad[0]), float(tilt_rad[1]))
        R = plate_rotation(qx, qy)
        r = prm.ball_radius_m
        # Tiny gap so the ball does not start in penetration.
        if lifts:
            s = self._pivot
            centre = R @ np.array([x, y, r + drop_height_m + 1e-5 + s]) + np.array(
                [0.0, 0.0, lift_m - s])
        else:
            centre = R @ np.array([x, y, r + drop_height_m + 1e-5])
        velocity = R @ np.array([vx, vy, 0.0])
        normal = R[:, 2]
        spin = np.cross(normal, velocity) / r
        p.resetBasePositionAndOrientation(self._ball, centre.tolist(), [0.0, 0.0, 0.0, 1.0],
                                          physicsClientId=cid)
        p.resetBaseVelocity(self._ball, velocity.tolist(), spin.tolist(), physicsClientId=cid)

    def set_tilt(self, theta_x: float, theta_y: float) -> None:
        """Joint position targets (the servo output), before the mounting offset is added.

        On a lifting plate (three servos) the height is held where it is: the braking oracle
        drives any rig through this per-axis servo model."""
        set_motor, plate, cid = self._p.setJointMotorControl2, self._plate, self._cid
        prm = self.params
        off_x, off_y = prm.mount_offset_rad
        force, gain, speed = (prm.joint_max_torque_nm, prm.joint_position_gain,
                              prm.joint_max_speed_radps)
        mode = self._p.POSITION_CONTROL
        jx, jy = self._joints
        set_motor(plate, jx, mode, targetPosition=theta_x + off_x, force=force,
                  positionGain=gain, maxVelocity=speed, physicsClientId=cid)
        set_motor(plate, jy, mode, targetPosition=theta_y + off_y, force=force,
                  positionGain=gain, maxVelocity=speed, physicsClientId=cid)
        if self.geometry.lifts:
            set_motor(plate, 0, mode, targetPosition=self._lifted[0], force=1e3 * force,
                      positionGain=gain, physicsClientId=cid)

    def drive_pose(self, lift_m: float, theta_x: float, theta_y: float, dt_s: float) -> None:
        """Three servos: move the plate from its last pose to this one during the next physics
        step (the forward kinematics of the servo positions, before the mounting offset).

        The plate is a kinematic body here: each joint is put where the last pose had it and
        driven at the velocity that reaches the new pose in ``dt_s``, with a force no load can
        resist, so the ball feels the plate's true motion (its tilt rate and vertical speed).

        Raises:
            PhysicsError: the plate does not lift (a two-servo scene).
        """
        if not self.geometry.lifts:
            raise PhysicsError("drive_pose needs a lifting plate (PlateGeometry(lifts=True))")
        h0, x0, y0 = self._lifted
        p, plate, cid = self._p, self._plate, self._cid
        off_x, off_y = self.params.mount_offset_rad
        now = (h0, x0 + off_x, y0 + off_y)
        reset = p.resetJointState
        if self._still and h0 == lift_m and x0 == theta_x and y0 == theta_y:
            # At rest: pinned where it is (the motors alone hold it only to the solver's
            # precision, and the ball's weight would creep it by 1e-6 rad a second).
            for j in (0, 1, 2):
                reset(plate, j, now[j], 0.0, cid)
            return
        rates = ((lift_m - h0) / dt_s, (theta_x - x0) / dt_s, (theta_y - y0) / dt_s)
        for j in (0, 1, 2):
            reset(plate, j, now[j], rates[j], cid)
        p.setJointMotorControlArray(plate, self._all_joints, p.VELOCITY_CONTROL,
                                    targetVelocities=rates, forces=(1e6, 1e6, 1e6),
                                    physicsClientId=cid)
        self._lifted = (lift_m, theta_x, theta_y)
        self._still = rates == (0.0, 0.0, 0.0)

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps of :attr:`dt_s`."""
        step, cid = self._p.stepSimulation, self._cid
        for _ in range(n):
            step(cid)

    def tilt(self) -> tuple[float, float]:
        """The plate's true tilt (θx, θy) in radians: the joint angles, mounting offset included."""
        (qx, _, _, _), (qy, _, _, _) = self._p.getJointStates(self._plate, self._joints,
                                                              physicsClientId=self._cid)
        return qx, qy

    def lift(self) -> float:
        """How far the plate's tilt axes are above their level height (metres; 0 on two
        servos)."""
        if not self.geometry.lifts:
            return 0.0
        return self._p.getJointState(self._plate, 0, physicsClientId=self._cid)[0]

    def ball_position_plate(self) -> tuple[float, float, float]:
        """The ball centre in the plate frame (metres); cheaper than :meth:`ball_state`."""
        p, cid = self._p, self._cid
        # Positional client ids: PyBullet parses keywords noticeably slower, and these run
        # every physics event of every control step.
        (px, py, pz), _ = p.getBasePositionAndOrientation(self._ball, cid)
        if self.geometry.lifts:
            (qz, _, _, _), (qx, _, _, _), (qy, _, _, _) = p.getJointStates(
                self._plate, self._all_joints, cid)
            pz -= qz - self._pivot
            cx, sx, cy, sy = math.cos(qx), math.sin(qx), math.cos(qy), math.sin(qy)
            return (cy * px + sx * sy * py - cx * sy * pz, cx * py + sx * pz,
                    sy * px - sx * cy * py + cx * cy * pz - self._pivot)
        (qx, _, _, _), (qy, _, _, _) = p.getJointStates(self._plate, self._joints, cid)
        cx, sx, cy, sy = math.cos(qx), math.sin(qx), math.cos(qy), math.sin(qy)
        return (cy * px + sx * sy * py - cx * sy * pz, cx * py + sx * pz,
                sy * px - sx * cy * py + cx * cy * pz)

    def ball_state(self) -> BallState:
        """The ball's true position and velocity in the world and plate frames."""
        p, cid = self._p, self._cid
        (px, py, pz), _ = p.getBasePositionAndOrientation(self._ball, cid)
        (vx, vy, vz), _ = p.getBaseVelocity(self._ball, cid)
        lifts = self.geometry.lifts
        if lifts:
            (qz, vlift, _, _), (qx, wx, _, _), (qy, wy, _, _) = p.getJointStates(
                self._plate, self._all_joints, cid)
            s = self._pivot
            # Relative to the tilt axes' crossing, which moves up at vlift.
            ax, ay, az = px, py, pz - (qz - s)
            vz_rel = vz - vlift
        else:
            (qx, wx, _, _), (qy, wy, _, _) = p.getJointStates(self._plate, self._joints, cid)
            s = 0.0
            ax, ay, az = px, py, pz
            vz_rel = vz
        # Plain floats: a handful of numpy calls on 3-vectors cost more than the arithmetic.
        cx, sx, cy, sy = math.cos(qx), math.sin(qx), math.cos(qy), math.sin(qy)
        # Plate angular velocity: wx about world x plus wy about the gimbal's y axis (0, cx, sx).
        ox, oy, oz = wx, wy * cx, wy * sx
        rx, ry = vx - (oy * az - oz * ay), vy - (oz * ax - ox * az)
        rz = vz_rel - (ox * ay - oy * ax)
        # R^T with R = Rx(θx) Ry(θy): rows are R's columns.
        u, v, w = (cy * ax + sx * sy * ay - cx * sy * az, cx * ay + sx * az,
                   sy * ax - sx * cy * ay + cx * cy * az - s)
        if lifts or self.geometry is not SQUARE:
            off = self.geometry.lost(u, v, self.params.plate_half_size_m) or w < 0.0
        else:
            half = self.params.plate_half_size_m
            off = abs(u) > half or abs(v) > half or w < 0.0
        # One array, four views of it: cheaper than four small arrays.
        pu, pv = cy * rx + sx * sy * ry - cx * sy * rz, cx * ry + sx * rz
        a = np.array((px, py, pz, vx, vy, vz, u, v, w, pu, pv,
                      sy * rx - sx * cy * ry + cx * cy * rz))
        return BallState(a[0:3], a[3:6], a[6:9], a[9:12], off, math.hypot(u, v),
                         math.hypot(pu, pv))

    def close(self) -> None:
        """Disconnect from PyBullet; the object cannot be used afterwards."""
        if not self._closed:
            self._closed = True
            # Already gone when the server died: nothing left to free.
            with contextlib.suppress(Exception):
                self._p.disconnect(physicsClientId=self._cid)

    def _check_open(self) -> None:
        if self._closed:
            raise PhysicsError("this PlatePhysics was closed; build a new one")

    @property
    def client_id(self) -> int:
        """The PyBullet physics client id (for advanced use: cameras, debug lines)."""
        return self._cid

    @property
    def body_ids(self) -> tuple[int, int]:
        """PyBullet body ids of (plate, ball)."""
        return self._plate, self._ball

    def __enter__(self) -> PlatePhysics:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # interpreter shutdown
            self.close()
