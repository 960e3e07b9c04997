"""Training configuration: bad values and files get errors that name the field and the value."""

from __future__ import annotations

from pathlib import Path

import pytest
from ballplate.training.config import SACConfig, load_config_file


@pytest.mark.parametrize("field", ["mirror_augmentation", "symmetric_policy", "bf16_matmuls",
                                   "compile"])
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
