"""The split of ``ballplate.sim.config``: the old import path still gives every public name, and
each name is the very object of its new home (no second copy that could drift)."""

from __future__ import annotations

import subprocess
import sys

import pytest

import ballplate.sim.config as config
import ballplate.sim.presets as presets
import ballplate.sim.randomization as randomization


@pytest.mark.parametrize("name", ["RandomizationConfig", "EpisodeParams", "sample_episode_params",
                                  "sample_start"])
def test_randomization_names_are_re_exported(name: str) -> None:
    assert getattr(config, name) is getattr(randomization, name)


@pytest.mark.parametrize("name", ["PRESETS", "make_config"])
def test_preset_names_are_re_exported(name: str) -> None:
    assert getattr(config, name) is getattr(presets, name)


def test_star_import_of_the_old_path_gives_every_public_name() -> None:
    namespace: dict[str, object] = {}
    exec("from ballplate.sim.config import *", namespace)  # noqa: S102 - the import under test
    assert set(config.__all__) <= set(namespace)
    assert namespace["make_config"] is presets.make_config


def test_an_unknown_name_is_still_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no attribute 'make_confg'"):
        config.make_confg  # noqa: B018 - the lookup under test


def test_the_config_classes_import_without_the_presets() -> None:
    code = ("import sys, ballplate.sim.config as c; c.EnvConfig(); "
            "print('ballplate.sim.presets' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "False"
