"""A simulated 4-wire resistive touch panel: what the firmware's ADC reads for a ball on it.

One reading, as the firmware takes it (``bp_touch.c``): drive the X layer (X+ high, X- low),
wait ``settle_s``, sample the voltage the Y layer picks up where the ball presses; drive the Y
layer, wait, sample X (``xy_offset_s`` after the X sample); then the pressure pair Z1/Z2 (Y+
high, X- low, sample X+ and Y-). :class:`PanelModel` turns the ball's plate-frame position,
velocity and contact force into those four ADC values:

- the resistive divider of one unit: ``raw = full_scale · (offset + gain · s)``, ``s`` the
  position as a share of the active side (:class:`ballplate.rigs.TouchSensor`'s gain/offset);
- edge non-linearity: ``s`` bends by ``edge_nonlinearity · (2s - 1)³`` along its axis and by
  half that times ``(2s - 1)(2t - 1)²`` across (the bus bars' pincushion), largest at the edges;
- noise: Gaussian, ``noise_counts`` per sample, then quantised to whole counts and clipped to
  the ADC's range;
- settling: the ADC input still carries a share ``exp(-settle_s / rc_time_constant_s)`` of
  what it held before the layer was switched (the previous axis's voltage);
- the time offset: Y is sampled ``xy_offset_s`` after X, where the moving ball has moved on;
- contact: below ``min_force_n`` (the ball in the air while it bounces, or pressing too
  lightly on a plate that drops away under it) the layers do not touch: the sense line's
  pull-down reads near 0, Z1 near 0 and Z2 near full scale, so the pressure is 0. Above it the
  touch resistance falls as the force grows, and the pressure rises.

Pure Python (``random`` and ``math``): the simulated device calls it at every reading.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from ballplate.rigs import TouchSensor

__all__ = ["PanelModel", "PanelReading", "contact_force_n"]

LAYER_OHMS = 300.0
"""Resistance of each layer between its bus bars (4-wire panels: 200-900 Ω)."""
LEAD_OHMS = 50.0
"""Bus bar, flex tail and connector resistance at each end of a layer."""
TOUCH_OHMS_AT_MIN_FORCE = 1000.0
"""Resistance between the layers when the force just reaches ``min_force_n`` (it falls in
proportion to the force above that)."""


@dataclass(frozen=True)
class PanelReading:
    """The four ADC values of one reading and when its samples were taken."""

    raw_x: int
    """X position voltage, ADC counts."""
    raw_y: int
    """Y position voltage, ADC counts (sampled ``xy_offset_us`` after X)."""
    z1: int
    """Pressure sample Z1 (X+ with Y+ driven high, X- low), ADC counts."""
    z2: int
    """Pressure sample Z2 (Y- likewise), ADC counts."""
    xy_offset_us: int
    """From the X sample to the Y sample (µs)."""
    touched: bool
    """Truth: the layers touched during this reading."""


def contact_force_n(physics: object) -> float:
    """Normal force between the ball and the plate in the physics scene's last step (N).

    ``physics`` is a :class:`ballplate.sim.physics.PlatePhysics`.
    """
    import pybullet

    plate, ball = physics.body_ids  # type: ignore[attr-defined]
    contacts = pybullet.getContactPoints(ball, plate,
                                         physicsClientId=physics.client_id)  # type: ignore[attr-defined]
    return float(sum(c[9] for c in contacts))


class PanelModel:
    """One panel unit: ball position, velocity and force in, ADC values out."""

    def __init__(self, sensor: TouchSensor, rng: random.Random,
                 rc_time_constant_s: float = 60e-6) -> None:
        """``rc_time_constant_s``: the panel's layer resistance times the line's and the
        filter capacitor's capacitance (300 Ω and 200 nF: 60 µs)."""
        if not isinstance(sensor, TouchSensor):
            raise TypeError(f"PanelModel needs a TouchSensor, got {type(sensor).__name__}")
        if not rc_time_constant_s > 0:
            raise ValueError(f"rc_time_constant_s must be > 0, got {rc_time_constant_s!r}")
        self.sensor = sensor
        self.rng = rng
        self.full_scale = sensor.full_scale
        self.carry_over = math.exp(-sensor.settle_s / rc_time_constant_s)
        """Share of the previous voltage still on the ADC input when a layer is sampled."""
        self._node = 0.0  # what the ADC input held at the end of the previous sample

    def share(self, x_m: float, y_m: float) -> tuple[float, float]:
        """Noiseless position along each layer as a share of the side, non-linearity included
        (0: the -x/-y edge, 1: the +x/+y edge; beyond the active area it is clipped)."""
        sen = self.sensor
        s = [min(1.0, max(0.0, (p - c) / w + 0.5))
             for p, c, w in ((x_m, sen.center_m[0], sen.size_m[0]),
                             (y_m, sen.center_m[1], sen.size_m[1]))]
        a, b = 2 * s[0] - 1, 2 * s[1] - 1
        e = sen.edge_nonlinearity
        return (s[0] + e * (a ** 3 + 0.5 * a * b * b), s[1] + e * (b ** 3 + 0.5 * b * a * a))

    def ideal_counts(self, x_m: float, y_m: float) -> tuple[float, float]:
        """What a settled, noiseless reading gives at a plate-frame point (counts, float)."""
        sen = self.sensor
        sx, sy = self.share(x_m, y_m)
        return (self.full_scale * (sen.offset[0] + sen.gain[0] * sx),
                self.full_scale * (sen.offset[1] + sen.gain[1] * sy))

    def _sample(self, settled: float) -> int:
        value = settled + (self._node - settled) * self.carry_over
        value += self.rng.gauss(0.0, self.sensor.noise_counts) if self.sensor.noise_counts else 0.0
        self._node = settled
        return int(min(self.full_scale, max(0, round(value))))

    def read(self, x_m: float, y_m: float, vx_mps: float, vy_mps: float,
             force_n: float) -> PanelReading:
        """One reading with the ball at ``(x_m, y_m)`` (plate frame, metres) moving at
        ``(vx_mps, vy_mps)`` and pressing with ``force_n`` when X is sampled."""
        sen = self.sensor
        dt = sen.xy_offset_s
        touched = force_n > sen.min_force_n
        full = self.full_scale
        if not touched:
            # The sense lines float down to their pull-downs; Z1 reads 0, Z2 full scale.
            raw_x, raw_y = self._sample(0.0), self._sample(0.0)
            z1, z2 = self._sample(0.0), self._sample(float(full))
            return PanelReading(raw_x, raw_y, z1, z2, round(dt * 1e6), False)
        cx, _ = self.ideal_counts(x_m, y_m)
        _, cy = self.ideal_counts(x_m + vx_mps * dt, y_m + vy_mps * dt)
        raw_x, raw_y = self._sample(cx), self._sample(cy)
        # Z1/Z2: Y+ high, X- low; the current runs X- -> (part of X) -> touch -> (part of Y) -> Y+.
        r_touch = TOUCH_OHMS_AT_MIN_FORCE * sen.min_force_n / force_n if sen.min_force_n else 0.0
        sx, sy = self.share(x_m, y_m)
        r_x = LEAD_OHMS + LAYER_OHMS * sx          # X- to the touch point along X
        r_y = LEAD_OHMS + LAYER_OHMS * (1.0 - sy)  # the touch point to Y+ along Y
        total = r_x + r_touch + r_y
        z1 = self._sample(full * r_x / total)
        z2 = self._sample(full * (r_x + r_touch) / total)
        return PanelReading(raw_x, raw_y, z1, z2, round(dt * 1e6), True)
