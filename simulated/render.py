"""Synthetic camera frames of the plate and the ball, drawn with OpenCV from projected geometry.

Everything is projected through the calibration's own camera model (``cv2.projectPoints`` with its
intrinsics, distortion and the camera's pose relative to the plate), so the tracker and the plate
mapping see exactly the geometry that calibration estimates on a real rig. The ball is drawn as its
true silhouette: the circle where the viewing cone touches the sphere, projected point by point,
which includes the perspective elongation of an off-axis sphere and the lens distortion.

What a frame can contain, set by :class:`RenderConfig`: the plate with ArUco markers in its
corners, a shaded ball with a highlight, lighting changes (overall gain and a brightness gradient),
sensor noise, motion blur along the ball's image velocity during the exposure, distractors beside
the plate (a ball-coloured strip, specks, discs of other hues, a large ball-coloured blob) and an
occluder covering part of the ball (a rim, a hand, a servo arm). Drawing costs about 1 ms at
640×480 (``benchmarks/bench_vision.py``); PyBullet's renderer takes 68 ms for the same frame.

:meth:`RenderConfig.realistic` adds what a real camera shows: the ball shaded per pixel (Lambert
diffuse and a Blinn-Phong specular highlight from the light's direction), its soft shadow on the
plate cast along that direction, an optional rolling shutter (each row where the ball was when
the row was exposed), uneven light and vignetting, JPEG (MJPEG) compression of the whole frame,
and a hand of the ball's colour (arm, palm, one to four fingers) reaching into the view, its
fingers over the ball in half of those frames; the ground truth says how much of the ball it
covers and where the image shows the ball's centre. About 4 ms at 640×480, half of it the JPEG
encode and decode.

The scene comes from any object with the fields of
``ballplate.simulated.world_state.WorldState``
(``ball_position_world_m``, ``ball_radius_m``, ``tilt_rad``, ``plate_half_size_m``,
``ball_visible``); this module does not import ``firmware_protocol``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from ballplate.calibration.file import SIM_BALL_BGR, Calibration
from ballplate.calibration.plate import PlatePose, plate_rotation
from ballplate.validation import require_range

__all__ = ["FrameRenderer", "GroundTruth", "RenderConfig", "Scene", "SceneState"]

_SHIFT = 4  # fixed-point bits for sub-pixel polygon vertices
_SCALE = 1 << _SHIFT

Colour = float | tuple[float, ...]
"""A colour as cv2 draws it: one grey level, or a BGR triple."""
Lit = Callable[[Sequence[float] | np.ndarray], tuple[float, float, float]]
"""A BGR colour under the frame's lighting gain (clipped to 255)."""
Shape = (tuple[str, np.ndarray] | tuple[str, np.ndarray, np.ndarray, float]
         | tuple[str, np.ndarray, tuple[float, float], float])
"""("poly", points), ("line", p0, p1, width) or ("ellipse", centre, half-axes, angle_deg), px."""
_RotatedRect = tuple[tuple[float, float], tuple[float, float], float]
_Circle = tuple[float, float, float]
DistractorSpec = tuple[_RotatedRect | list[_Circle] | _Circle, np.ndarray]
"""A rotated rectangle, circles or one circle (px), and its BGR colour."""
Distractor = tuple[str, DistractorSpec]
"""(kind, spec) of an object on the table beside the plate."""


class SceneState(Protocol):
    """What a frame is drawn of: a :class:`Scene`, or any object with the WorldState fields
    (``ball_visible`` and ``ball_velocity_world_mps`` are read where present)."""

    @property
    def ball_position_world_m(self) -> Sequence[float] | np.ndarray: ...
    @property
    def ball_radius_m(self) -> float: ...
    @property
    def tilt_rad(self) -> Sequence[float]: ...
    @property
    def plate_half_size_m(self) -> float: ...


def _fill_polygon(img: np.ndarray, points: np.ndarray, color: Colour,
                  line_type: int = cv2.LINE_AA) -> None:
    """Fill one polygon with sub-pixel vertices (``points`` in pixels, float)."""
    cv2.fillPoly(img, [np.round(points * _SCALE).astype(np.int32)], color, line_type, _SHIFT)
_SILHOUETTE_POINTS = 32


@dataclass(frozen=True)
class Scene:
    """What the camera looks at (the WorldState fields, plus an optional ball velocity)."""

    ball_position_world_m: np.ndarray
    """Ball centre in the world frame (3,), metres."""
    ball_radius_m: float
    """Ball radius (metres)."""
    tilt_rad: tuple[float, float]
    """Plate tilt (θx, θy), radians."""
    plate_half_size_m: float
    """Half the side of the square plate (metres)."""
    ball_visible: bool = True
    """False when there is no ball in the scene."""
    ball_velocity_world_mps: np.ndarray | None = None
    """Ball velocity in the world frame (3,), m/s, for motion blur; None for none."""

    def __post_init__(self) -> None:
        p = np.asarray(self.ball_position_world_m, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"Scene.ball_position_world_m must be 3 finite numbers, "
                             f"got {self.ball_position_world_m!r}")
        for name in ("ball_radius_m", "plate_half_size_m"):
            require_range("Scene", name, getattr(self, name), lo=0, lo_open=True)
        if not all(math.isfinite(t) for t in self.tilt_rad):
            raise ValueError(f"Scene.tilt_rad must be finite, got {self.tilt_rad!r}")
        v = self.ball_velocity_world_mps
        if v is not None and not np.all(np.isfinite(np.asarray(v, dtype=float))):
            object.__setattr__(self, "ball_velocity_world_mps", None)

    @classmethod
    def of(cls, state: SceneState, velocity_world_mps: np.ndarray | None = None) -> Scene:
        """A scene from any object with the WorldState fields."""
        if isinstance(state, Scene) and velocity_world_mps is None:
            return state
        return cls(np.asarray(state.ball_position_world_m, dtype=float).reshape(3),
                   float(state.ball_radius_m),
                   (float(state.tilt_rad[0]), float(state.tilt_rad[1])),
                   float(state.plate_half_size_m), bool(getattr(state, "ball_visible", True)),
                   velocity_world_mps if velocity_world_mps is not None
                   else getattr(state, "ball_velocity_world_mps", None))


@dataclass(frozen=True)
class RenderConfig:
    """Appearance and disturbances of the synthetic frames."""

    ball_bgr: tuple[int, int, int] = SIM_BALL_BGR
    """Ball colour (BGR) under unit lighting: an orange ping-pong ball."""
    plate_bgr: tuple[int, int, int] = (222, 226, 228)
    """Plate top colour (BGR)."""
    background_bgr: tuple[int, int, int] = (62, 70, 78)
    """Colour of the table around the plate (BGR)."""
    markers: bool = True
    """Draw the calibration's ArUco markers on the plate."""
    shading: bool = True
    """Shade the ball (darker limb, highlight) instead of a flat disc."""
    noise_std: float = 2.0
    """Standard deviation of the sensor noise (grey levels); 0 for none."""
    gain_range: tuple[float, float] = (1.0, 1.0)
    """Overall lighting gain drawn uniformly per frame from this range."""
    gradient_levels: float = 0.0
    """Largest brightness offset of a lighting gradient across the image (grey levels)."""
    exposure_s: float = 0.0
    """Exposure time for motion blur along the ball's image velocity (seconds)."""
    distractors: int = 0
    """How many distractor objects to place beside the plate (fixed for the renderer)."""
    occlusion_fraction: tuple[float, float] = (0.0, 0.0)
    """Share of the ball's diameter covered by an occluder, drawn uniformly per frame."""
    seed: int | None = 0
    """Seed of the renderer's random generator (noise, lighting, distractors, occluder)."""
    physical_shading: bool = False
    """Shade the ball per pixel (Lambert diffuse + Blinn-Phong specular highlight from
    ``light_direction``) instead of the two-tone disc of ``shading``."""
    light_direction: tuple[float, float, float] = (-0.35, 0.45, 1.0)
    """Direction towards the main light in the world frame (x, y, z up); normalised."""
    ambient: float = 0.35
    """Share of the ball's colour lit by ambient light (physical shading)."""
    specular: float = 0.6
    """Strength of the specular highlight, 0..1 of white (physical shading)."""
    shininess: float = 40.0
    """Blinn-Phong exponent of the highlight (larger: smaller, sharper highlight)."""
    shadow_strength: float = 0.0
    """Darkening at the centre of the ball's soft shadow on the plate, 0..1; 0 for none."""
    shadow_softness: float = 0.35
    """Blur of the shadow's edge (Gaussian sigma as a share of the ball's apparent radius)."""
    rolling_shutter_s: float = 0.0
    """Read-out time of a rolling shutter, top row to bottom row (seconds); 0: global shutter."""
    vignetting: float = 0.0
    """Share of brightness lost in the image corners (radial cos^4-like fall-off); 0 for none."""
    uneven_light: float = 0.0
    """Strength of a broad uneven illumination (a spotlight whose centre varies per frame):
    brightness varies by about ± this share across the image; 0 for none."""
    jpeg_quality: int = 0
    """Compress each frame as JPEG at this quality (1-100, as an MJPEG camera does, with 4:2:0
    chroma subsampling); 0 for none."""
    hand_probability: float = 0.0
    """Probability per frame that a hand (palm, arm, one to four fingers) reaches into the view
    towards the ball; its fingers cover part of the ball in about half of those frames."""
    hand_bgr: tuple[int, int, int] = (95, 140, 215)
    """Skin colour of the hand (BGR) under unit lighting. The default, a tanned skin tone, lies
    inside the ball's HSV range of the simulated rig: it is a ball-coloured occluder."""

    def __post_init__(self) -> None:
        own = "RenderConfig"
        require_range(own, "noise_std", self.noise_std, lo=0, hi=50)
        lo, hi = self.gain_range
        if not (0 < lo <= hi <= 3):
            raise ValueError(f"RenderConfig.gain_range must satisfy 0 < low <= high <= 3, "
                             f"got {self.gain_range!r}")
        require_range(own, "gradient_levels", self.gradient_levels, lo=0, hi=127)
        require_range(own, "exposure_s", self.exposure_s, lo=0, hi=0.1, unit="s")
        require_range(own, "distractors", self.distractors, lo=0, hi=20, integer=True)
        olo, ohi = self.occlusion_fraction
        if not (0 <= olo <= ohi < 1):
            raise ValueError(f"RenderConfig.occlusion_fraction must satisfy 0 <= low <= high < 1, "
                             f"got {self.occlusion_fraction!r}")
        light = np.asarray(self.light_direction, dtype=float)
        if light.shape != (3,) or not np.all(np.isfinite(light)) or light[2] <= 0.05 * \
                np.linalg.norm(light):
            raise ValueError(f"RenderConfig.light_direction must be 3 finite numbers pointing "
                             f"up (z > 0), got {self.light_direction!r}")
        for name in ("ambient", "specular", "shadow_strength", "vignetting", "uneven_light",
                     "hand_probability"):
            require_range(own, name, getattr(self, name), lo=0, hi=1)
        require_range(own, "shininess", self.shininess, lo=1, hi=1000)
        require_range(own, "shadow_softness", self.shadow_softness, lo=0, hi=2)
        require_range(own, "rolling_shutter_s", self.rolling_shutter_s, lo=0, hi=0.1, unit="s")
        require_range(own, "jpeg_quality", self.jpeg_quality, lo=0, hi=100, integer=True)

    @classmethod
    def realistic(cls, **overrides: object) -> RenderConfig:
        """What a hobby USB camera over a real plate delivers: a shaded ball with a specular
        highlight and a soft shadow, motion blur over an 8 ms exposure, sensor noise, lighting
        that changes from frame to frame, uneven light and vignetting, MJPEG compression, and
        a skin-coloured hand reaching into the view in 10 % of the frames. ``overrides`` replace
        any field (e.g. ``hand_probability=0`` or ``rolling_shutter_s=0.02``)."""
        settings: dict[str, object] = {
            "physical_shading": True, "specular": 0.6, "shadow_strength": 0.45,
            "exposure_s": 0.008, "noise_std": 3.0, "gain_range": (0.8, 1.15),
            "vignetting": 0.25, "uneven_light": 0.15, "jpeg_quality": 80,
            "hand_probability": 0.1}
        settings.update(overrides)
        return cls(**settings)


@dataclass(frozen=True)
class GroundTruth:
    """The truth behind one rendered frame."""

    ball_visible: bool
    """Whether a ball is in the frame."""
    ball_center_px: np.ndarray
    """Projection of the ball centre (2,), pixels (NaN when not visible)."""
    ball_plate_m: np.ndarray
    """Ball centre in the plate frame (x, y), metres."""
    ball_height_m: float
    """Height of the ball centre above the plate surface (metres; the radius when it rolls)."""
    ball_radius_px: float
    """Apparent ball radius (pixels)."""
    visible_fraction: float
    """Share of the ball's diameter not covered by the occluder."""
    plate_pose: PlatePose
    """Plate -> camera pose of this frame."""
    gain: float
    """Lighting gain of this frame."""
    covered_fraction: float = 0.0
    """Share of the ball's silhouette area hidden by the occluder or a hand."""
    hand_in_view: bool = False
    """Whether a hand reaches into this frame."""
    row_time_s: float = 0.0
    """With a rolling shutter: when the row of the ball's centre was exposed, relative to the
    frame's time (the ball is seen where it was then)."""
    ball_center_seen_px: np.ndarray | None = None
    """Where the image shows the ball's centre: ``ball_center_px`` with a global shutter, the
    centre at ``row_time_s`` with a rolling one."""


class FrameRenderer:
    """Draws frames of one rig (its calibration) for scenes (WorldState-like objects)."""

    def __init__(self, calibration: Calibration, config: RenderConfig | None = None) -> None:
        self.calibration = calibration
        self.config = config or RenderConfig()
        cam = calibration.camera
        self.width, self.height = cam.image_size
        self._K = cam.camera_matrix
        self._dist = cam.dist_coeffs
        self._rng = np.random.default_rng(self.config.seed)
        self._world = calibration.plate.level_pose()
        self._pivot = np.array([0.0, 0.0, calibration.plate.pivot_height_m])
        self._noise: tuple[np.ndarray, np.ndarray] | None = None
        if self.config.noise_std > 0:
            pad = 32
            noise = self._rng.normal(0, self.config.noise_std,
                                     (self.height + pad, self.width + pad, 3))
            noise = np.clip(np.round(noise), -255, 255)
            self._noise = (np.clip(noise, 0, 255).astype(np.uint8),
                           np.clip(-noise, 0, 255).astype(np.uint8))
        self._gradients: list[tuple[np.ndarray, np.ndarray]] = []
        if self.config.gradient_levels > 0:
            ys, xs = np.mgrid[0:self.height, 0:self.width].astype(np.float32)
            for angle in np.linspace(0, 2 * math.pi, 8, endpoint=False):
                ramp = (math.cos(angle) * (xs / self.width - 0.5)
                        + math.sin(angle) * (ys / self.height - 0.5)) * 2
                ramp = np.round(ramp * self.config.gradient_levels)
                ramp = np.repeat(ramp[:, :, None], 3, axis=2)
                self._gradients.append((np.clip(ramp, 0, 255).astype(np.uint8),
                                        np.clip(-ramp, 0, 255).astype(np.uint8)))
        self._light_maps = self._make_light_maps()
        light = np.asarray(self.config.light_direction, dtype=float)
        self._light_world = light / np.linalg.norm(light)
        self._marker_cells = self._marker_layout()
        self._distractors = self._make_distractors(self.config.distractors)

    def _make_light_maps(self, count: int = 6) -> list[np.ndarray]:
        """Multiplicative illumination maps (vignetting x uneven light), 3-channel uint8 in units
        of 1/128, one per spotlight position."""
        cfg = self.config
        if cfg.vignetting == 0 and cfg.uneven_light == 0:
            return []
        ys, xs = np.mgrid[0:self.height, 0:self.width].astype(np.float32)
        cx, cy = self._K[0, 2], self._K[1, 2]
        r2 = ((xs - cx) ** 2 + (ys - cy) ** 2) / float(cx**2 + cy**2)
        vignette = 1.0 - cfg.vignetting * r2 * (1.2 - 0.2 * r2)
        rng = np.random.default_rng(None if cfg.seed is None else cfg.seed + 2)
        sigma2 = 2 * (0.45 * self.width) ** 2
        maps = []
        for _ in range(count if cfg.uneven_light > 0 else 1):
            sx, sy = rng.uniform(0, self.width), rng.uniform(0, self.height)
            spot = np.exp(-((xs - sx) ** 2 + (ys - sy) ** 2) / sigma2)
            light = vignette * (1.0 + cfg.uneven_light * (2.0 * spot - 1.0))
            m = np.clip(np.round(light * 128), 0, 255).astype(np.uint8)
            maps.append(cv2.merge([m, m, m]))
        return maps

    # ---- geometry -------------------------------------------------------------------------------

    def plate_pose(self, tilt_rad: tuple[float, float]) -> PlatePose:
        """Plate -> camera pose at a tilt (same joint model as the plate calibration)."""
        return self.calibration.plate.pose(tilt_rad)

    def _project_camera_frame(self, points_cam: np.ndarray) -> np.ndarray:
        projected, _ = cv2.projectPoints(points_cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                         self._K, self._dist)
        return projected.reshape(-1, 2)

    def _marker_layout(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per marker: plate-frame grid points (7x7 for a 4x4 dictionary) and white-cell mask."""
        layout = self.calibration.plate.aruco
        if layout is None or not self.config.markers:
            return []
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, layout.dictionary))
        out = []
        for m in layout.markers:
            cells = dictionary.markerSize + 2
            bits = cv2.aruco.generateImageMarker(dictionary, m.marker_id, cells, borderBits=1)
            step = m.size_m / cells
            j, i = np.meshgrid(np.arange(cells + 1), np.arange(cells + 1))
            grid = np.stack([m.center_m[0] - m.size_m / 2 + j * step,
                             m.center_m[1] + m.size_m / 2 - i * step,
                             np.zeros_like(j, dtype=float)], axis=-1).reshape(-1, 3)
            out.append((grid, bits > 127))
        return out

    def _make_distractors(self, count: int) -> list[Distractor]:
        """Static objects on the table beside the plate, in image coordinates."""
        rng = np.random.default_rng(None if self.config.seed is None else self.config.seed + 1)
        corners = self._project_plate_outline(self._world, 1)
        left, right = corners[:, 0].min(), corners[:, 0].max()
        out: list[Distractor] = []
        ball = np.array(self.config.ball_bgr, dtype=float)
        kinds = ["strip", "specks", "yellow", "red", "blob"]
        # Beside the plate, clear of it at any tilt (the plate outline moves ~10 % when tilted),
        # so a distractor never touches the ball in the image: it must be rejected by its shape,
        # size or hue, not by luck.
        span = right - left
        keep_out = (left - 0.12 * span, right + 0.12 * span)
        sizes = {"strip": 45.0, "specks": 28.0, "yellow": 25.0, "red": 25.0, "blob": 52.0}
        for k in range(count):
            kind = kinds[k % len(kinds)]
            size = sizes[kind]
            bands = [(size + 2.0, keep_out[0] - size),
                     (keep_out[1] + size, self.width - size - 2.0)]
            bands = [b for b in bands if b[1] > b[0]]
            if not bands:
                continue  # no room beside the plate in this image
            lo_x, hi_x = bands[int(rng.integers(len(bands)))]
            x = rng.uniform(lo_x, hi_x)
            y = rng.uniform(size + 2.0, self.height - size - 2.0)
            if kind == "strip":
                length, width, angle = rng.uniform(50, 88), rng.uniform(5, 9), rng.uniform(0, 180)
                out.append((kind, (((x, y), (width, length), angle), ball)))
            elif kind == "specks":
                pts = [(x + rng.uniform(-24, 24), y + rng.uniform(-24, 24), rng.uniform(1.5, 3))
                       for _ in range(6)]
                out.append((kind, (pts, ball)))
            elif kind == "yellow":
                out.append((kind, ((x, y, rng.uniform(15, 25)), np.array([30.0, 215, 235]))))
            elif kind == "red":
                out.append((kind, ((x, y, rng.uniform(15, 25)), np.array([60.0, 30, 200]))))
            else:
                out.append((kind, ((x, y, rng.uniform(48, 52)), ball)))
        return out

    def _project_plate_outline(self, pose: PlatePose, subdivisions: int = 8,
                               half_size_m: float | None = None) -> np.ndarray:
        h = self.calibration.plate.plate_half_size_m if half_size_m is None else half_size_m
        if self.calibration.plate.extra.get("shape") == "round":  # a rig's round plate
            a = np.linspace(0, 2 * math.pi, 16 * subdivisions, endpoint=False)
            pts = np.column_stack([h * np.cos(a), h * np.sin(a), np.zeros(len(a))])
            return self._project_camera_frame(pts @ pose.rotation.T + pose.translation_m)
        t = np.linspace(-h, h, subdivisions, endpoint=False)
        edges = [np.stack([t, np.full_like(t, h)], 1), np.stack([np.full_like(t, h), -t], 1),
                 np.stack([-t, np.full_like(t, -h)], 1), np.stack([np.full_like(t, -h), t], 1)]
        outline = np.concatenate(edges)
        pts = np.column_stack([outline, np.zeros(len(outline))])
        cam = pts @ pose.rotation.T + pose.translation_m
        return self._project_camera_frame(cam)

    def ball_silhouette(self, center_cam_m: np.ndarray, radius_m: float) -> np.ndarray | None:
        """Pixels (n, 2) of the ball's outline: the projected circle where the viewing cone
        touches the sphere. None when the camera is inside or behind the ball."""
        d2 = float(center_cam_m @ center_cam_m)
        if center_cam_m[2] <= radius_m or d2 <= radius_m**2:
            return None
        d = math.sqrt(d2)
        axis = center_cam_m / d
        q = center_cam_m * (1 - radius_m**2 / d2)
        rho = radius_m * math.sqrt(d2 - radius_m**2) / d
        helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = np.cross(axis, helper)
        u /= np.linalg.norm(u)
        v = np.cross(axis, u)
        a = np.linspace(0, 2 * math.pi, _SILHOUETTE_POINTS, endpoint=False)
        circle = q + rho * (np.cos(a)[:, None] * u + np.sin(a)[:, None] * v)
        return self._project_camera_frame(np.vstack([circle, center_cam_m]))

    # ---- drawing --------------------------------------------------------------------------------

    def render(self, state: SceneState) -> tuple[np.ndarray, GroundTruth]:
        """One BGR frame (height, width, 3) uint8 of the scene, and its ground truth."""
        cfg = self.config
        scene = Scene.of(state)
        rng = self._rng
        gain = float(rng.uniform(*cfg.gain_range)) if cfg.gain_range[0] < cfg.gain_range[1] \
            else cfg.gain_range[0]

        def lit(bgr: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
            c = np.minimum(np.asarray(bgr, dtype=float) * gain, 255.0)
            return (float(c[0]), float(c[1]), float(c[2]))

        img = np.empty((self.height, self.width, 3), np.uint8)
        # cv2 fills a whole image ~50x faster than numpy broadcasting a 3-vector.
        cv2.rectangle(img, (0, 0), (self.width, self.height), lit(cfg.background_bgr), -1)
        for kind, spec in self._distractors:
            self._draw_distractor(img, kind, spec, lit)
        pose = self.plate_pose(scene.tilt_rad)
        outline = self._project_plate_outline(pose, half_size_m=scene.plate_half_size_m)
        _fill_polygon(img, outline, lit(cfg.plate_bgr))
        if self._marker_cells:
            self._draw_markers(img, pose, lit)

        R = plate_rotation(*scene.tilt_rad)
        ball_plate = R.T @ (scene.ball_position_world_m - self._pivot) + self._pivot
        center_cam = self._world.rotation @ scene.ball_position_world_m + \
            self._world.translation_m
        truth_center = np.full(2, np.nan)
        radius_px = float("nan")
        visible_fraction, covered, row_time = 1.0, 0.0, 0.0
        seen_center: np.ndarray | None = None
        silhouette = self.ball_silhouette(center_cam, scene.ball_radius_m) \
            if scene.ball_visible else None
        hand = bool(cfg.hand_probability > 0 and rng.uniform() < cfg.hand_probability)
        if silhouette is not None:
            outline_px, truth_center = silhouette[:-1], silhouette[-1]
            radius_px = float(np.mean(np.linalg.norm(outline_px - truth_center, axis=1)))
            if cfg.shadow_strength > 0:
                self._draw_shadow(img, pose, ball_plate, scene.ball_radius_m, radius_px)
            self._draw_ball(img, outline_px, truth_center, radius_px, lit, gain, center_cam)
            velocity_px = self._image_velocity(scene, center_cam)
            if cfg.exposure_s > 0 and velocity_px is not None:
                self._blur_ball(img, velocity_px * cfg.exposure_s, truth_center, radius_px)
            if cfg.rolling_shutter_s > 0 and velocity_px is not None:
                row_time = self._rolling_shutter(img, velocity_px, truth_center, radius_px)
                seen_center = truth_center + velocity_px * row_time
            lo, hi = cfg.occlusion_fraction
            cover = _Cover(outline_px, truth_center, radius_px) if hi > 0 or hand else None
            if hi > 0:
                visible_fraction = 1.0 - float(rng.uniform(lo, hi))
                self._draw_occluder(img, truth_center, radius_px, 1.0 - visible_fraction, lit,
                                    cover)
            if hand:
                self._draw_hand(img, truth_center, radius_px, lit, cover)
            if cover is not None:
                covered = cover.fraction()
        elif hand:
            centre = np.array([rng.uniform(0.2, 0.8) * self.width,
                               rng.uniform(0.2, 0.8) * self.height])
            # Sized as it would be next to a ball at that place on the plate.
            size = self._K[0, 0] * scene.ball_radius_m / float(self._world.translation_m[2])
            self._draw_hand(img, centre, size, lit, None)
        if self._light_maps:
            light_map = self._light_maps[int(rng.integers(len(self._light_maps)))]
            cv2.multiply(img, light_map, dst=img, scale=1 / 128)
        if self._gradients:
            pos, neg = self._gradients[int(rng.integers(len(self._gradients)))]
            cv2.add(img, pos, dst=img)
            cv2.subtract(img, neg, dst=img)
        if self._noise is not None:
            dy, dx = (int(v) for v in rng.integers(0, 32, 2))
            pos_n, neg_n = self._noise
            cv2.add(img, pos_n[dy:dy + self.height, dx:dx + self.width], dst=img)
            cv2.subtract(img, neg_n[dy:dy + self.height, dx:dx + self.width], dst=img)
        if cfg.jpeg_quality > 0:
            ok, data = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, cfg.jpeg_quality])
            if ok:
                img = cv2.imdecode(data, cv2.IMREAD_COLOR)
        truth = GroundTruth(silhouette is not None, truth_center, ball_plate[:2].copy(),
                            float(ball_plate[2]), radius_px, visible_fraction, pose, gain,
                            covered, hand, row_time,
                            truth_center.copy() if seen_center is None else seen_center)
        return img, truth

    def _draw_markers(self, img: np.ndarray, pose: PlatePose, lit: Lit) -> None:
        grids = np.concatenate([g for g, _ in self._marker_cells])
        cam = grids @ pose.rotation.T + pose.translation_m
        pix = np.round(self._project_camera_frame(cam) * _SCALE).astype(np.int32)
        black, white = [], []
        offset = 0
        for grid, bits in self._marker_cells:
            n = bits.shape[0] + 1
            g = pix[offset:offset + len(grid)].reshape(n, n, 2)
            offset += len(grid)
            black.append(np.array([g[0, 0], g[0, -1], g[-1, -1], g[-1, 0]]))
            for i, j in zip(*np.nonzero(bits), strict=True):
                white.append(np.array([g[i, j], g[i, j + 1], g[i + 1, j + 1], g[i + 1, j]]))
        cv2.fillPoly(img, black, lit((20, 20, 20)), cv2.LINE_AA, _SHIFT)
        if white:
            cv2.fillPoly(img, white, lit(self.config.plate_bgr), cv2.LINE_AA, _SHIFT)

    def _draw_ball(self, img: np.ndarray, outline: np.ndarray, center: np.ndarray,
                   radius_px: float, lit: Lit, gain: float, center_cam: np.ndarray) -> None:
        color = np.asarray(self.config.ball_bgr, dtype=float)
        if self.config.physical_shading:
            self._draw_ball_lit(img, outline, center, radius_px, color * gain, gain, center_cam)
            return
        if not self.config.shading:
            _fill_polygon(img, outline, lit(color))
            return
        _fill_polygon(img, outline, lit(color * 0.78))
        inner = center + (outline - center) * 0.8
        _fill_polygon(img, inner, lit(color))
        highlight = center + np.array([-0.3, -0.3]) * radius_px
        cv2.circle(img, tuple(int(v) for v in np.round(highlight * _SCALE)),
                   int(round(0.22 * radius_px * _SCALE)), lit(color * 0.65 + 255 * 0.35),
                   -1, cv2.LINE_AA, _SHIFT)

    def _box(self, center: np.ndarray, half: float) -> tuple[int, int, int, int] | None:
        x0, y0 = max(int(center[0] - half), 0), max(int(center[1] - half), 0)
        x1 = min(int(math.ceil(center[0] + half)) + 1, self.width)
        y1 = min(int(math.ceil(center[1] + half)) + 1, self.height)
        return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None

    def _draw_ball_lit(self, img: np.ndarray, outline: np.ndarray, center: np.ndarray,
                       radius_px: float, albedo: np.ndarray, gain: float,
                       center_cam: np.ndarray) -> None:
        """Per-pixel Lambert + Blinn-Phong shading of the sphere, blended at its anti-aliased
        silhouette."""
        cfg = self.config
        box = self._box(center, radius_px + 3)
        if box is None:
            return
        x0, y0, x1, y1 = box
        alpha = np.zeros((y1 - y0, x1 - x0), np.uint8)
        _fill_polygon(alpha, outline - (x0, y0), 255)
        ys, xs = np.mgrid[y0:y1, x0:x1].astype(np.float32)
        dx, dy = (xs - center[0]) / radius_px, (ys - center[1]) / radius_px
        rho = np.sqrt(dx * dx + dy * dy)
        scale = np.maximum(rho, 1.0)
        dx, dy = dx / scale, dy / scale
        nz = np.sqrt(np.maximum(0.0, 1.0 - dx * dx - dy * dy))
        light = self._world.rotation @ self._light_world
        view = -center_cam / np.linalg.norm(center_cam)
        half = light + view
        half /= np.linalg.norm(half)
        # Camera frame: x right, y down, z forward; the visible hemisphere faces -z.
        diffuse = np.clip(dx * light[0] + dy * light[1] - nz * light[2], 0.0, 1.0)
        spec = np.clip(dx * half[0] + dy * half[1] - nz * half[2], 0.0, 1.0) ** cfg.shininess
        shade = cfg.ambient + (1.0 - cfg.ambient) * diffuse
        color = shade[..., None] * albedo + (255.0 * gain * cfg.specular * spec)[..., None]
        a = (alpha.astype(np.float32) / 255.0)[..., None]
        roi = img[y0:y1, x0:x1]
        roi[:] = np.clip(roi * (1.0 - a) + color * a, 0, 255).astype(np.uint8)

    def _draw_shadow(self, img: np.ndarray, pose: PlatePose, ball_plate: np.ndarray,
                     ball_radius_m: float, radius_px: float) -> None:
        """The ball's soft shadow on the plate, cast along the light direction."""
        cfg = self.config
        light = pose.rotation.T @ (self._world.rotation @ self._light_world)
        if light[2] <= 0.05:
            return
        centre = ball_plate - light * (ball_plate[2] / light[2])
        e1 = light[:2] / max(float(np.hypot(*light[:2])), 1e-9)
        e2 = np.array([-e1[1], e1[0]])
        a = np.linspace(0, 2 * math.pi, 24, endpoint=False)
        flat = centre[:2] + ball_radius_m * (np.outer(np.cos(a) / light[2], e1)
                                             + np.outer(np.sin(a), e2))
        pts = np.column_stack([flat, np.zeros(len(flat))]) @ pose.rotation.T + pose.translation_m
        pix = self._project_camera_frame(pts)
        sigma = max(cfg.shadow_softness * radius_px, 0.5)
        lo, hi = pix.min(axis=0) - 3 * sigma, pix.max(axis=0) + 3 * sigma
        box = self._box((lo + hi) / 2, float(np.max(hi - lo)) / 2)
        if box is None:
            return
        x0, y0, x1, y1 = box
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        _fill_polygon(mask, pix - (x0, y0), 255)
        # Two box filters approximate the Gaussian at a fraction of its cost (sigma² = 2(w²-1)/12).
        w = max(1, int(round(math.sqrt(6 * sigma * sigma + 1))))
        soft = cv2.blur(cv2.blur(mask, (w, w)), (w, w)).astype(np.float32)
        factor = 1.0 - (cfg.shadow_strength / 255.0) * soft
        roi = img[y0:y1, x0:x1]
        roi[:] = (roi * factor[..., None]).astype(np.uint8)

    def _image_velocity(self, scene: Scene, center_cam: np.ndarray) -> np.ndarray | None:
        """The ball centre's image velocity (px/s), or None without a scene velocity."""
        if scene.ball_velocity_world_mps is None:
            return None
        dt = 1e-3
        step = self._world.rotation @ np.asarray(scene.ball_velocity_world_mps, float) * dt
        ends = self._project_camera_frame(np.stack([center_cam - step / 2,
                                                    center_cam + step / 2]))
        return (ends[1] - ends[0]) / dt

    def _blur_ball(self, img: np.ndarray, delta: np.ndarray, center_px: np.ndarray,
                   radius_px: float) -> None:
        """Motion blur: the ball's window averaged along its image path during the exposure."""
        length = float(np.hypot(*delta))
        if length < 1.0:
            return
        k = int(math.ceil(length / 2)) + 1
        kernel = np.zeros((2 * k + 1, 2 * k + 1), np.float32)
        p0 = (k - delta / 2) * _SCALE
        p1 = (k + delta / 2) * _SCALE
        cv2.line(kernel, tuple(int(v) for v in np.round(p0)), tuple(int(v) for v in np.round(p1)),
                 1.0, 1, cv2.LINE_AA, _SHIFT)
        kernel /= kernel.sum()
        box = self._box(center_px, math.ceil(radius_px) + 2 * k + 2)
        if box is None:
            return
        x0, y0, x1, y1 = box
        roi = img[y0:y1, x0:x1]
        roi[:] = cv2.filter2D(roi, -1, kernel, borderType=cv2.BORDER_REPLICATE)

    def _rolling_shutter(self, img: np.ndarray, velocity_px: np.ndarray, center_px: np.ndarray,
                         radius_px: float) -> float:
        """Shift each row of the ball's window to where the ball was when that row was exposed;
        returns the exposure time of the centre's row relative to the frame time."""
        readout = self.config.rolling_shutter_s

        def row_time(y: np.ndarray | float) -> np.ndarray | float:
            return (np.asarray(y, np.float32) / self.height - 0.5) * readout

        shift = float(np.hypot(*velocity_px)) * readout
        box = self._box(center_px, radius_px + 4 + shift)
        if box is None:
            return float(row_time(center_px[1]))
        x0, y0, x1, y1 = box
        ys, xs = np.mgrid[y0:y1, x0:x1].astype(np.float32)
        t = row_time(ys)
        map_x = xs - x0 - velocity_px[0] * t
        map_y = ys - y0 - velocity_px[1] * t
        roi = img[y0:y1, x0:x1]
        roi[:] = cv2.remap(roi.copy(), map_x.astype(np.float32), map_y.astype(np.float32),
                           cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return float(row_time(center_px[1]))

    def _draw_occluder(self, img: np.ndarray, center: np.ndarray, radius_px: float,
                       fraction: float, lit: Lit, cover: _Cover | None = None) -> None:
        """A dark bar covering ``fraction`` of the ball's diameter from a random side."""
        angle = float(self._rng.uniform(0, 2 * math.pi))
        n = np.array([math.cos(angle), math.sin(angle)])
        t = np.array([-n[1], n[0]])
        edge = center + n * radius_px * (1 - 2 * fraction)
        far = edge + n * 1.5 * radius_px
        poly = np.array([edge + t * 1.5 * radius_px, far + t * 1.5 * radius_px,
                         far - t * 1.5 * radius_px, edge - t * 1.5 * radius_px])
        shape = [("poly", poly)]
        _draw_shapes(img, shape, lit((45, 45, 50)))
        if cover is not None:
            cover.add(shape)

    def _draw_hand(self, img: np.ndarray, center: np.ndarray, radius_px: float, lit: Lit,
                   cover: _Cover | None) -> None:
        """A skin-coloured hand reaching towards the ball: an arm, a palm and one to four
        fingers; in half of the frames the fingertips lie over the ball."""
        rng, r = self._rng, radius_px
        phi = float(rng.uniform(0, 2 * math.pi))
        u = np.array([math.cos(phi), math.sin(phi)])  # from the ball towards the palm
        v = np.array([-u[1], u[0]])
        over = rng.uniform() < 0.5
        tip = float(rng.uniform(-0.9, 0.7) if over else rng.uniform(1.1, 4.0))
        fingers = int(rng.integers(1, 5))
        width = float(rng.uniform(0.75, 1.0)) * r
        length = float(rng.uniform(2.5, 3.5)) * r
        lateral = float(rng.uniform(-0.8, 0.8)) * r
        offsets = lateral + (np.arange(fingers) - (fingers - 1) / 2) * width * 1.1
        base = np.asarray(self.config.hand_bgr, dtype=float)
        shapes: list[Shape] = []
        colors = []
        for off in offsets:
            t0 = center + u * (tip + float(rng.uniform(-0.3, 0.3))) * r + v * off
            shapes.append(("line", t0, t0 + u * length, width))
            colors.append(lit(base * float(rng.uniform(0.9, 1.05))))
        # An adult palm is about 100 x 85 mm, a ping-pong ball 40 mm across.
        palm = center + u * (tip * r + length + 2.2 * r) + v * lateral
        shapes.append(("ellipse", palm, (2.5 * r, 2.1 * r), math.degrees(phi)))
        colors.append(lit(base * 0.95))
        shapes.append(("line", palm, palm + u * 14 * r, 2.6 * r))
        colors.append(lit(base * 0.9))
        for shape, color in zip(shapes, colors, strict=True):
            _draw_shapes(img, [shape], color)
        if cover is not None:
            cover.add(shapes)

    @staticmethod
    def _draw_distractor(img: np.ndarray, kind: str, spec: DistractorSpec, lit: Lit) -> None:
        if kind == "strip":
            rect, color = spec
            box = cv2.boxPoints(rect)
            _fill_polygon(img, box, lit(color))
        elif kind == "specks":
            pts, color = spec
            for x, y, r in pts:
                cv2.circle(img, (int(x * _SCALE), int(y * _SCALE)), int(r * _SCALE), lit(color),
                           -1, cv2.LINE_AA, _SHIFT)
        else:
            (x, y, r), color = spec
            cv2.circle(img, (int(x * _SCALE), int(y * _SCALE)), int(r * _SCALE), lit(color), -1,
                       cv2.LINE_AA, _SHIFT)


def _draw_shapes(target: np.ndarray, shapes: Sequence[Shape], color: Colour,
                 offset: np.ndarray | None = None, line_type: int = cv2.LINE_AA) -> None:
    """Draw polygons ("poly", points), round-capped thick lines ("line", p0, p1, width) and
    filled ellipses ("ellipse", centre, half-axes, angle_deg) in pixel coordinates, shifted by
    ``-offset``."""
    o = np.zeros(2) if offset is None else offset
    for shape in shapes:
        kind = shape[0]
        if kind == "poly":
            _fill_polygon(target, shape[1] - o, color, line_type)
        elif kind == "line":
            p0, p1 = (tuple(int(v) for v in np.round((p - o) * _SCALE)) for p in shape[1:3])
            cv2.line(target, p0, p1, color, max(1, int(round(shape[3]))), line_type, _SHIFT)
        else:
            c = tuple(int(v) for v in np.round((shape[1] - o) * _SCALE))
            axes = tuple(int(round(a * _SCALE)) for a in shape[2])
            cv2.ellipse(target, c, axes, shape[3], 0, 360, color, -1, line_type, _SHIFT)


class _Cover:
    """How much of the ball's silhouette the occluders drawn over it hide (a window mask)."""

    def __init__(self, outline: np.ndarray, center: np.ndarray, radius_px: float) -> None:
        self.origin = np.floor(center - radius_px - 2)
        size = int(math.ceil(2 * radius_px + 5))
        self.ball = np.zeros((size, size), np.uint8)
        _draw_shapes(self.ball, [("poly", outline)], 1, self.origin, cv2.LINE_8)
        self.hidden = np.zeros_like(self.ball)

    def add(self, shapes: Sequence[Shape]) -> None:
        _draw_shapes(self.hidden, shapes, 1, self.origin, cv2.LINE_8)

    def fraction(self) -> float:
        area = int(self.ball.sum())
        return float((self.ball & self.hidden).sum()) / area if area else 0.0
