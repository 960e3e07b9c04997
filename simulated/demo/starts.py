"""Where the demo drops its balls: the seeded scenario set of the starts, and the physics each
start gives the simulated device (the simulator's, for the same start)."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

from ballplate.simulated.demo.config import DemoConfig

if TYPE_CHECKING:
    from ballplate.sim.scenarios import Scenario, ScenarioSet

__all__ = ["demo_starts", "device_episode", "is_default_rig"]


def is_default_rig(rig: Any) -> bool:
    """True for the ``rig`` rig (by content: the demo then runs exactly as before rigs)."""
    from ballplate.rigs import load_rig

    return bool(rig.content_hash() == load_rig("rig").content_hash())


def demo_starts(cfg: DemoConfig, rig: Any = None) -> ScenarioSet:
    """The scenario set whose starts the demo drops balls at: ``cfg.scenarios`` drawn with
    ``cfg.seed``, or for 'mixed' the nominal and edge sets' starts alternating; for ``rig`` (a
    :class:`ballplate.rigs.Rig` other than the ``rig`` rig) that rig's sets
    (:func:`ballplate.sim.presets.config_for_rig`: edge starts in the outer quarter of its
    radius).

    Raises:
        ValueError: ``cfg.scenarios`` names no scenario set.
    """
    from ballplate.sim.scenarios import make_scenarios

    config = None
    if rig is not None and not is_default_rig(rig):
        from ballplate.sim.presets import config_for_rig

        config = config_for_rig(rig)
    if cfg.scenarios != "mixed":
        return make_scenarios(cfg.scenarios, cfg.episodes, cfg.seed, config=config)
    half = (cfg.episodes + 1) // 2
    nominal = make_scenarios("nominal", half, cfg.seed, config=config)
    edge = make_scenarios("edge", half, cfg.seed, config=config)
    mixed = [s for pair in zip(nominal.scenarios, edge.scenarios, strict=True) for s in pair]
    return replace(nominal, name="mixed", scenarios=tuple(mixed[:cfg.episodes]))


def device_episode(starts: ScenarioSet, scenario: Scenario) -> dict[str, Any]:
    """The ``drop_ball`` keywords that give the device a scenario's physics: the simulator's
    episode parameters (ball, contact, servo speed, mount offset, linkage gain and trim)."""
    from ballplate.sim.config import EpisodeParams

    params = EpisodeParams(**{k: tuple(v) if isinstance(v, list) else v
                              for k, v in scenario.options["params"].items()})
    return {"physics": params.physics(starts.config.physics).to_dict(),
            "servo_gain": params.servo_gain, "servo_offset_rad": params.servo_offset_rad}
