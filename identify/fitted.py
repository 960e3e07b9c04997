"""An identified plate (``fitted.json`` from ``ballplate-identify``) as simulator settings.

``ballplate-train --env-params fitted.json`` and ``ballplate-eval --env-params fitted.json``
read it here: :func:`fitted_env_kwargs` gives the randomisation ranges centred on the fit (for
``make_config`` / ``gym.make``), :func:`fitted_physics` the identified episode parameters
(what the ``nominal`` and ``edge`` scenario sets use instead of the preset's centre).
"""

from __future__ import annotations

import json
import math
from dataclasses import fields
from pathlib import Path
from typing import Any

from ballplate.sim.config import EnvConfig
from ballplate.sim.presets import make_config
from ballplate.sim.randomization import EpisodeParams, RandomizationConfig

__all__ = ["FittedPlateError", "fitted_config", "fitted_env_kwargs", "fitted_physics",
           "load_fitted"]

_START_FIELDS = set(RandomizationConfig._START_FIELDS)


class FittedPlateError(ValueError):
    """A ``--env-params`` file that is not a usable fit; the message says what to redo."""


def load_fitted(path: str | Path) -> dict[str, Any]:
    """Read and check ``fitted.json``: ``physics`` and ``ranges`` must be complete and valid.

    Raises:
        FittedPlateError: missing, not JSON, another schema, or values the simulator refuses.
    """
    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except OSError as exc:
        raise FittedPlateError(f"--env-params {p}: cannot read it ({exc.strerror}); give the "
                               f"file written by ballplate-identify") from None
    except json.JSONDecodeError as exc:
        raise FittedPlateError(f"--env-params {p}: not JSON ({exc.msg}); give the file "
                               f"written by ballplate-identify") from None
    if not isinstance(doc, dict) or doc.get("schema") != "ballplate-fitted-plate":
        raise FittedPlateError(f"--env-params {p}: not a fitted plate (schema "
                               f"'ballplate-fitted-plate'); run ballplate-identify RUN_DIR -o "
                               f"{p.name}")
    physics, ranges = doc.get("physics"), doc.get("ranges")
    if not isinstance(physics, dict) or not isinstance(ranges, dict):
        raise FittedPlateError(f"--env-params {p}: 'physics' and 'ranges' must be objects; "
                               f"re-run ballplate-identify")
    try:
        EpisodeParams(**{k: tuple(v) if isinstance(v, list) else v for k, v in physics.items()})
        make_config("rig", **_range_overrides(ranges))
    except (TypeError, ValueError) as exc:
        raise FittedPlateError(f"--env-params {p}: {exc}; re-run ballplate-identify") from None
    return doc


def _range_overrides(ranges: dict[str, Any]) -> dict[str, Any]:
    known = {f.name for f in fields(RandomizationConfig)} - _START_FIELDS
    unknown = sorted(set(ranges) - known - _START_FIELDS)
    if unknown:
        raise ValueError(f"unknown ranges {unknown}")
    return {k: tuple(float(x) for x in v) for k, v in ranges.items() if k in known}


def fitted_env_kwargs(path: str | Path) -> dict[str, Any]:
    """Environment keywords (RandomizationConfig fields) of the fitted ranges, JSON-ready."""
    ranges = _range_overrides(load_fitted(path)["ranges"])
    return {k: [v[0], v[1]] for k, v in ranges.items()}


def fitted_physics(path: str | Path) -> dict[str, Any]:
    """The identified episode parameters (the keys of ``info["params"]``)."""
    physics = dict(load_fitted(path)["physics"])
    hz = float(physics["camera_hz"])
    if math.isfinite(hz) and hz > 0:
        physics["camera_phase_s"] = min(float(physics["camera_phase_s"]), 0.5 / hz)
    return physics


def fitted_config(path: str | Path, preset: str = "rig") -> EnvConfig:
    """The preset's configuration with the fitted ranges."""
    return make_config(preset, **{k: tuple(v) for k, v in fitted_env_kwargs(path).items()})
