"""Training configuration: bad values and files get errors that name the field and the value."""

from __future__ import annotations

from pathlib import Path

import pytest

from ballplate.training.config import SACConfig, load_config_file


@pytest.mark.parametrize("field", ["mirror_augmentation", "symmetric_policy", "compile"])
@pytest.mark.parametrize("value", ["false", 1, None])
def test_switches_must_be_booleans(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=rf"SACConfig\.{field} must be true or false.*{value!r}"):
        SACConfig(**{field: value})


def test_a_quoted_false_in_a_toml_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "run.toml"
    path.write_text('mirror_augmentation = "false"\n')
    with pytest.raises(ValueError, match=r"mirror_augmentation must be true or false"):
        SACConfig.from_dict(load_config_file(path))
    path.write_text("mirror_augmentation = false\nsymmetric_policy = true\n")
    cfg = SACConfig.from_dict(load_config_file(path))
    assert cfg.mirror_augmentation is False and cfg.symmetric_policy is True


def test_bad_values_and_unknown_fields_name_themselves(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"SACConfig\.actor_lr must be a positive.*-0\.1"):
        SACConfig(actor_lr=-0.1)
    with pytest.raises(ValueError, match=r"unknown SACConfig field.*'mirror_augmentatoin'"):
        SACConfig.from_dict({"mirror_augmentatoin": True})
    bad = tmp_path / "bad.toml"
    bad.write_text("seed = [\n")
    with pytest.raises(ValueError, match=r"not valid TOML"):
        load_config_file(bad)


@pytest.mark.parametrize(("values", "message"), [
    ({"batch_size": "128"}, r"SACConfig\.batch_size must be an integer, got '128' \(a string"),
    ({"actor_lr": "3e-4"}, r"SACConfig\.actor_lr must be a number, got '3e-4' \(a string"),
    ({"actor_lr": True}, r"SACConfig\.actor_lr must be a number, got True \(a boolean"),
    ({"num_envs": True}, r"SACConfig\.num_envs must be an integer, got True"),
    ({"buffer_size": 1e6}, r"SACConfig\.buffer_size must be an integer, got 1000000\.0"),
    ({"hidden_sizes": ["256", "256"]}, r"SACConfig\.hidden_sizes must be a list of integers"),
    ({"target_entropy": "-2"}, r"SACConfig\.target_entropy must be a number or None"),
    ({"env_preset": 3}, r"SACConfig\.env_preset must be a string, got 3"),
    ({"env_kwargs": [1]}, r"SACConfig\.env_kwargs must be a table"),
])
def test_values_of_the_wrong_type_are_refused_by_name(values: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        SACConfig.from_dict(values)


def test_a_quoted_number_in_a_toml_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "run.toml"
    path.write_text('batch_size = "128"\n')
    with pytest.raises(ValueError, match=r"SACConfig\.batch_size must be an integer.*'128'"):
        SACConfig.from_dict(load_config_file(path))
    path.write_text("batch_size = 128\nactor_lr = 1e-3\nmax_wall_s = 60\n"
                    "hidden_sizes = [64, 64]\ntarget_entropy = -2\n")
    cfg = SACConfig.from_dict(load_config_file(path))
    assert (cfg.batch_size, cfg.actor_lr, cfg.max_wall_s) == (128, 1e-3, 60)
    assert cfg.hidden_sizes == (64, 64) and cfg.target_entropy == -2


def test_the_shipped_config_files_load() -> None:
    for path in sorted(Path(__file__).resolve().parents[2].glob("training/configs/*.toml")):
        SACConfig.from_dict(load_config_file(path))
