"""A deploy session: the loop with its camera, tracker, estimator, policy, supervisor, link and
telemetry, opened and closed as one (:class:`DeploySession`). ``ballplate-deploy``
(:mod:`ballplate.deploy.cli`), the demo and the excitation run their loops through it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from ballplate.atomic import prepare_output_dir, write_json_atomic
from ballplate.calibration.file import Calibration
from ballplate.calibration.servo import RigServoMap, ServoMap
from ballplate.calibration.tracker import BallLocator
from ballplate.deploy.camera import Camera
from ballplate.deploy.link import SupervisedLink, link_config_for
from ballplate.deploy.loop import ControlLoop, CycleResult, Locator, LoopConfig
from ballplate.deploy.runtime import PolicySpec, make_builder, safety_config
from ballplate.deploy.supervisor import SafetySupervisor
from ballplate.deploy.telemetry import TelemetryLog, load_telemetry, plot_telemetry, summarize
from ballplate.deploy.view import LiveView, ViewLocator

__all__ = ["DeploySession", "rig_servo_map"]

def rig_servo_map(calibration: Calibration, rig: Any) -> ServoMap | RigServoMap:
    """The servo map of a session: the calibration's two-servo
    :class:`~ballplate.calibration.servo.ServoMap` (no rig, or a two-servo rig calibrated with
    ``ballplate-calibrate``), else the rig's :class:`~ballplate.calibration.servo.RigServoMap`
    (three servos; or the rig's own simulated calibration,
    :func:`ballplate.calibration.file.rig_calibration`, whose device maps through the rig's
    mechanism).

    Raises:
        ballplate.rigs.RigError: the rig fails its checks (one line).
    """
    if rig is None:
        return calibration.servo_map()
    plate = calibration.plate
    simulated_rig = plate.method == "synthetic" and plate.extra.get("rig") == rig.name
    if rig.servo_count != 2 or simulated_rig:
        return RigServoMap(rig)
    return calibration.servo_map()


class DeploySession:
    """One run of the loop with its parts; a context manager that always levels and disarms.

    ``truth`` (simulation only) returns the true plate-frame ball position for the telemetry;
    ``locator`` replaces the tracker (default: the calibration's
    :class:`ballplate.calibration.tracker.BallLocator`; the demo's ground-truth diagnostic passes
    another).

    ``rig`` (a :class:`ballplate.rigs.Rig`; None: the calibration's two-servo plate) sets the
    servo map: a two-servo rig keeps the calibration's
    :class:`~ballplate.calibration.servo.ServoMap` (the ``rig`` rig's figures unchanged), any
    other gets the rig's :class:`~ballplate.calibration.servo.RigServoMap` (its device mapping;
    ``servo_map`` passes one with per-arm direction and offset). The set-point has one angle per
    servo, and the telemetry one ``servoN_deg`` column per servo.

    Raises:
        ballplate.rigs.RigError: the rig fails its checks (one line).
    """

    def __init__(self, policy: PolicySpec, calibration: Calibration, camera: Camera,
                 link: SupervisedLink, out_dir: str | Path,
                 truth: Callable[[], tuple[float, float] | None] | None = None,
                 tilt_limit_rad: float | None = None, locator: Locator | None = None,
                 view: LiveView | None = None, rig: Any = None,
                 servo_map: ServoMap | RigServoMap | None = None) -> None:
        self.policy = policy
        self.calibration = calibration
        self.camera = camera
        self.link = link
        self.out_dir = prepare_output_dir(out_dir)
        self.rig = rig
        if servo_map is None:
            servo_map = rig_servo_map(calibration, rig)
        self.servo_map = servo_map
        self.servo_count = int(getattr(servo_map, "servo_count", 2))
        """Servos of the set-point (2, or a rig's 3)."""
        self.view = view
        """A :class:`ballplate.deploy.view.LiveView` fed by the loop, closed with the session."""
        if locator is None:
            locator = BallLocator(calibration)
        if view is not None:
            locator = ViewLocator(locator, view)
        safety = safety_config(policy, tilt_limit_rad)
        # The device levels the plate on its own (watchdog, DISARM): it must know where level is.
        link.configure(link_config_for(self.servo_map, safety.tilt_limit_rad,
                                       config=link.config))
        self.telemetry = TelemetryLog(self.out_dir / "telemetry.csv",
                                      servo_count=self.servo_count)
        self.loop = ControlLoop(
            camera=camera, locator=locator,
            builder=make_builder(policy, calibration),
            controller=policy.controller,
            supervisor=SafetySupervisor(safety, policy.period_s),
            tilt_to_servo=self.servo_map.tilt_to_servo, link=link,
            config=LoopConfig(period_s=policy.period_s,
                              camera_latency_s=self._camera_latency()),
            telemetry=self.telemetry, truth=truth)
        self.summary: dict[str, Any] | None = None

    def _camera_latency(self) -> float:
        # A synthetic frame is stamped with its exposure time; a real one when it arrived, so the
        # estimator dates it back by the latency the policy was trained with.
        return 0.0 if self.camera.stamps_exposure else self.policy.assumed_latency_s

    def __enter__(self) -> DeploySession:
        try:
            self.camera.open()
            try:
                self.link.connect()
            except BaseException:
                self.camera.close()
                raise
        except BaseException:
            self.telemetry.discard()  # no header-only telemetry of a run that never started
            raise
        return self

    def run(self, duration_s: float | None = None,
            should_stop: Callable[[], bool] | None = None,
            on_cycle: Callable[[CycleResult], None] | None = None) -> None:
        """Run the loop (levels the plate at the end, also on Ctrl-C)."""
        if self.view is not None:
            on_cycle = self.view.wrap(on_cycle)
        self.loop.run(duration_s, should_stop, on_cycle)

    def __exit__(self, *exc: object) -> None:
        try:
            self.loop.level_plate()
        finally:
            self.link.close()
            self.camera.close()
            if self.view is not None:
                self.view.close()
            self.finish()

    def finish(self, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """Close the telemetry, write summary.json and the plots; return the summary."""
        path = self.telemetry.close()
        columns = load_telemetry(path)
        sensor = getattr(self.camera, "summary", None)  # a touch source's own figures
        summary = summarize(columns, self.loop.scheduler.stats.deadline_misses,
                            {"policy": self.policy.name, "period_s": self.policy.period_s,
                             **(sensor() if callable(sensor) else {}),
                             **(self.summary or {}), **(extra or {})},
                            period_s=self.policy.period_s)
        self.summary = summary
        write_json_atomic(self.out_dir / "summary.json", summary)
        if summary["cycles"]:
            plot_telemetry(columns, self.out_dir, self.calibration.plate.plate_half_size_m)
        return summary
