"""One word across commands: ``--policy`` names a controller or policy, ``default`` is the shipped
policy everywhere, and the old ``--controller`` spelling still works without being advertised."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


def test_eval_runs_the_shipped_policy_by_name(tmp_path: Path, capsys) -> None:
    from ballplate.training.evaluate import main

    assert main(["--policy", "default", "--scenarios", "nominal", "--episodes", "1",
                 "--out", str(tmp_path), "--no-progress", "--no-figures"]) == 0
    assert "| default | nominal |" in capsys.readouterr().out
    assert json.loads((tmp_path / "default_rig_nominal.json").read_text())["episodes"] == 1


def test_eval_keeps_the_old_spelling_as_a_hidden_alias(tmp_path: Path, capsys) -> None:
    from ballplate.training.evaluate import main

    assert main(["--controller", "pid", "--episodes", "1", "--out", str(tmp_path),
                 "--no-progress", "--no-figures"]) == 0
    assert "| pid | nominal |" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    assert "--policy" in text and "--controller" not in text


@pytest.mark.parametrize("module", ["ballplate.simulated.demo", "ballplate.deploy.cli"])
def test_deploy_commands_take_policy_default(module: str) -> None:
    import importlib

    parser = importlib.import_module(module)._parser()
    extra = ["--port", "/dev/null", "--calibration", "sim"] if module.endswith("cli") else []
    assert parser.parse_args(extra).policy == "default"
    assert parser.parse_args(["--policy", "lqr", *extra]).policy == "lqr"
    assert "--controller" not in parser.format_help()


def test_demo_keeps_the_old_spelling() -> None:
    from ballplate.simulated.demo import _parser

    assert _parser().parse_args(["--controller", "pid"]).policy == "pid"
