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

The scene comes from any object with the fields of
``ballplate.firmware_protocol.world_state.WorldState``
(``ball_position_world_m``, ``ball_radius_m``, ``tilt_rad``, ``plate_half_size_m``,
``ball_visible``); this module does not import ``firmware_protocol``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from ballplate.calibration.file import SIM_BALL_BGR, Calibration
from ballplate.calibration.plate import PlatePose, plate_rotation

__all__ = ["FrameRenderer", "GroundTruth", "RenderConfig", "Scene"]

_SHIFT = 4  # fixed-point bits for sub-pixel polygon vertices
_SCALE = 1 << _SHIFT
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
        if not (math.isfinite(self.ball_radius_m) and self.ball_radius_m > 0):
            raise ValueError(f"Scene.ball_radius_m must be positive, got {self.ball_radius_m!r}")
        if not (math.isfinite(self.plate_half_size_m) and self.plate_half_size_m > 0):
            raise ValueError(f"Scene.plate_half_size_m must be positive, "
                             f"got {self.plate_half_size_m!r}")
        if not all(math.isfinite(t) for t in self.tilt_rad):
            raise ValueError(f"Scene.tilt_rad must be finite, got {self.tilt_rad!r}")
        v = self.ball_velocity_world_mps
        if v is not None and not np.all(np.isfinite(np.asarray(v, dtype=float))):
            object.__setattr__(self, "ball_velocity_world_mps", None)

    @classmethod
    def of(cls, state: Any, velocity_world_mps: np.ndarray | None = None) -> Scene:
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

    def __post_init__(self) -> None:
        if not (math.isfinite(self.noise_std) and 0 <= self.noise_std <= 50):
            raise ValueError(f"RenderConfig.noise_std must be in [0, 50], got {self.noise_std!r}")
        lo, hi = self.gain_range
        if not (0 < lo <= hi <= 3):
            raise ValueError(f"RenderConfig.gain_range must satisfy 0 < low <= high <= 3, "
                             f"got {self.gain_range!r}")
        if not (0 <= self.gradient_levels <= 127):
            raise ValueError(f"RenderConfig.gradient_levels must be in [0, 127], "
                             f"got {self.gradient_levels!r}")
        if not (0 <= self.exposure_s <= 0.1):
            raise ValueError(f"RenderConfig.exposure_s must be in [0, 0.1] s, "
                             f"got {self.exposure_s!r}")
        if not (0 <= self.distractors <= 20):
            raise ValueError(f"RenderConfig.distractors must be in [0, 20], "
                             f"got {self.distractors!r}")
        olo, ohi = self.occlusion_fraction
        if not (0 <= olo <= ohi < 1):
            raise ValueError(f"RenderConfig.occlusion_fraction must satisfy 0 <= low <= high < 1, "
                             f"got {self.occlusion_fraction!r}")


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
        self._marker_cells = self._marker_layout()
        self._distractors = self._make_distractors(self.config.distractors)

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

    def _make_distractors(self, count: int) -> list[tuple[str, Any]]:
        """Static objects on the table beside the plate, in image coordinates."""
        rng = np.random.default_rng(None if self.config.seed is None else self.config.seed + 1)
        corners = self._project_plate_outline(self._world, 1)
        left, right = corners[:, 0].min(), corners[:, 0].max()
        out = []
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

    def render(self, state: Any) -> tuple[np.ndarray, GroundTruth]:
        """One BGR frame (height, width, 3) uint8 of the scene, and its ground truth."""
        cfg = self.config
        scene = Scene.of(state)
        rng = self._rng
        gain = float(rng.uniform(*cfg.gain_range)) if cfg.gain_range[0] < cfg.gain_range[1] \
            else cfg.gain_range[0]

        def lit(bgr: Any) -> tuple[float, float, float]:
            c = np.minimum(np.asarray(bgr, dtype=float) * gain, 255.0)
            return (float(c[0]), float(c[1]), float(c[2]))

        img = np.empty((self.height, self.width, 3), np.uint8)
        # cv2 fills a whole image ~50x faster than numpy broadcasting a 3-vector.
        cv2.rectangle(img, (0, 0), (self.width, self.height), lit(cfg.background_bgr), -1)
        for kind, spec in self._distractors:
            self._draw_distractor(img, kind, spec, lit)
        pose = self.plate_pose(scene.tilt_rad)
        outline = self._project_plate_outline(pose, half_size_m=scene.plate_half_size_m)
        cv2.fillPoly(img, [np.round(outline * _SCALE).astype(np.int32)], lit(cfg.plate_bgr),
                     cv2.LINE_AA, _SHIFT)
        if self._marker_cells:
            self._draw_markers(img, pose, lit)

        R = plate_rotation(*scene.tilt_rad)
        ball_plate = R.T @ (scene.ball_position_world_m - self._pivot) + self._pivot
        center_cam = self._world.rotation @ scene.ball_position_world_m + \
            self._world.translation_m
        truth_center = np.full(2, np.nan)
        radius_px = float("nan")
        visible_fraction = 1.0
        silhouette = self.ball_silhouette(center_cam, scene.ball_radius_m) \
            if scene.ball_visible else None
        if silhouette is not None:
            outline_px, truth_center = silhouette[:-1], silhouette[-1]
            radius_px = float(np.mean(np.linalg.norm(outline_px - truth_center, axis=1)))
            self._draw_ball(img, outline_px, truth_center, radius_px, lit)
            if cfg.exposure_s > 0 and scene.ball_velocity_world_mps is not None:
                self._blur_ball(img, scene, center_cam, truth_center, radius_px)
            lo, hi = cfg.occlusion_fraction
            if hi > 0:
                visible_fraction = 1.0 - float(rng.uniform(lo, hi))
                self._draw_occluder(img, truth_center, radius_px, 1.0 - visible_fraction, lit)
        if self._gradients:
            pos, neg = self._gradients[int(rng.integers(len(self._gradients)))]
            cv2.add(img, pos, dst=img)
            cv2.subtract(img, neg, dst=img)
        if self._noise is not None:
            dy, dx = (int(v) for v in rng.integers(0, 32, 2))
            pos_n, neg_n = self._noise
            cv2.add(img, pos_n[dy:dy + self.height, dx:dx + self.width], dst=img)
            cv2.subtract(img, neg_n[dy:dy + self.height, dx:dx + self.width], dst=img)
        truth = GroundTruth(silhouette is not None, truth_center, ball_plate[:2].copy(),
                            float(ball_plate[2]), radius_px, visible_fraction, pose, gain)
        return img, truth

    def _draw_markers(self, img: np.ndarray, pose: PlatePose, lit: Any) -> None:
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
                   radius_px: float, lit: Any) -> None:
        color = np.asarray(self.config.ball_bgr, dtype=float)
        if not self.config.shading:
            cv2.fillPoly(img, [np.round(outline * _SCALE).astype(np.int32)], lit(color),
                         cv2.LINE_AA, _SHIFT)
            return
        cv2.fillPoly(img, [np.round(outline * _SCALE).astype(np.int32)], lit(color * 0.78),
                     cv2.LINE_AA, _SHIFT)
        inner = center + (outline - center) * 0.8
        cv2.fillPoly(img, [np.round(inner * _SCALE).astype(np.int32)], lit(color),
                     cv2.LINE_AA, _SHIFT)
        highlight = center + np.array([-0.3, -0.3]) * radius_px
        cv2.circle(img, tuple(int(v) for v in np.round(highlight * _SCALE)),
                   int(round(0.22 * radius_px * _SCALE)), lit(color * 0.65 + 255 * 0.35),
                   -1, cv2.LINE_AA, _SHIFT)

    def _blur_ball(self, img: np.ndarray, scene: Scene, center_cam: np.ndarray,
                   center_px: np.ndarray, radius_px: float) -> None:
        assert scene.ball_velocity_world_mps is not None
        half = 0.5 * self.config.exposure_s * np.asarray(scene.ball_velocity_world_mps, float)
        ends = self._project_camera_frame(np.stack([
            center_cam - self._world.rotation @ half, center_cam + self._world.rotation @ half]))
        delta = ends[1] - ends[0]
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
        r = int(math.ceil(radius_px)) + 2 * k + 2
        x0, y0 = max(int(center_px[0]) - r, 0), max(int(center_px[1]) - r, 0)
        x1, y1 = min(int(center_px[0]) + r + 1, self.width), min(int(center_px[1]) + r + 1,
                                                                  self.height)
        if x1 <= x0 or y1 <= y0:
            return
        roi = img[y0:y1, x0:x1]
        roi[:] = cv2.filter2D(roi, -1, kernel, borderType=cv2.BORDER_REPLICATE)

    def _draw_occluder(self, img: np.ndarray, center: np.ndarray, radius_px: float,
                       fraction: float, lit: Any) -> None:
        """A dark bar covering ``fraction`` of the ball's diameter from a random side."""
        angle = float(self._rng.uniform(0, 2 * math.pi))
        n = np.array([math.cos(angle), math.sin(angle)])
        t = np.array([-n[1], n[0]])
        edge = center + n * radius_px * (1 - 2 * fraction)
        far = edge + n * 1.5 * radius_px
        poly = np.array([edge + t * 1.5 * radius_px, far + t * 1.5 * radius_px,
                         far - t * 1.5 * radius_px, edge - t * 1.5 * radius_px])
        cv2.fillPoly(img, [np.round(poly * _SCALE).astype(np.int32)], lit((45, 45, 50)),
                     cv2.LINE_AA, _SHIFT)

    @staticmethod
    def _draw_distractor(img: np.ndarray, kind: str, spec: Any, lit: Any) -> None:
        if kind == "strip":
            rect, color = spec
            box = cv2.boxPoints(rect)
            cv2.fillPoly(img, [np.round(box * _SCALE).astype(np.int32)], lit(color),
                         cv2.LINE_AA, _SHIFT)
        elif kind == "specks":
            pts, color = spec
            for x, y, r in pts:
                cv2.circle(img, (int(x * _SCALE), int(y * _SCALE)), int(r * _SCALE), lit(color),
                           -1, cv2.LINE_AA, _SHIFT)
        else:
            (x, y, r), color = spec
            cv2.circle(img, (int(x * _SCALE), int(y * _SCALE)), int(r * _SCALE), lit(color), -1,
                       cv2.LINE_AA, _SHIFT)
