"""A policy made for one rig is refused on another, by ballplate-eval and by deploy's loader
(one line); a policy without rig metadata was made for the ``rig`` rig."""

from __future__ import annotations

from pathlib import Path

import onnx
import pytest

from ballplate.deploy.policy import PolicyMismatchError, default_policy_path
from ballplate.deploy.runtime import load_policy
from ballplate.rigs import load_rig
from ballplate.training.evaluate import main as eval_main
from ballplate.training.export import rig_metadata


def _policy_for(rig_name: str, out: Path) -> Path:
    """The shipped policy with the rig metadata ballplate-export writes for ``rig_name``."""
    model = onnx.load(str(default_policy_path()))
    meta = {p.key: p.value for p in model.metadata_props}
    assert "rig_hash" not in meta  # shipped before rigs: taken as made for `rig`
    extra = {k: v if isinstance(v, str) else str(v) for k, v in rig_metadata(rig_name).items()}
    for key, value in extra.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(model, str(out))
    return out


def test_export_metadata_names_the_rig_and_what_the_loop_needs() -> None:
    meta = rig_metadata("moab")
    assert meta["rig_name"] == "moab" and meta["rig_hash"] == load_rig("moab").content_hash()
    assert (meta["servo_count"], meta["plate_shape"], meta["plate_size_m"]) == (3, "round", 0.1125)
    assert meta["control_hz"] == 30.0
    # Presets stand for their rig: nominal is the rig rig.
    assert rig_metadata("nominal")["rig_hash"] == load_rig("rig").content_hash()


def test_deploy_refuses_another_rigs_policy(tmp_path: Path) -> None:
    moab_policy = _policy_for("moab", tmp_path / "moab.onnx")
    with pytest.raises(PolicyMismatchError, match="made for rig 'moab'.*not rig 'rig'") as err:
        load_policy(str(moab_policy))  # deploy's default: the rig rig
    assert "\n" not in str(err.value)
    assert load_policy(str(moab_policy), rig="moab").metadata["rig_name"] == "moab"
    # No rig metadata: made for `rig`; refused on the moab.
    assert load_policy("default").name == "default"
    with pytest.raises(PolicyMismatchError, match="made for rig 'rig'"):
        load_policy("default", rig="moab")


def test_classical_controllers_in_deploy_take_the_rigs_contract() -> None:
    spec = load_policy("lqr", rig="moab")
    assert spec.period_s == pytest.approx(1 / 30) and spec.controller.made_for[0] == "moab"
    assert load_policy("lqr").period_s == 0.02  # today's, for the rig rig
    assert load_policy("moab-pid", rig="moab").controller.config.kp_deg_per_m == 75.0


def test_eval_refuses_another_rigs_policy_with_one_line(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture) -> None:
    moab_policy = _policy_for("moab", tmp_path / "moab.onnx")
    code = eval_main(["--policy", str(moab_policy), "--scenarios", "nominal", "--episodes", "1",
                      "--no-progress", "--no-figures", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "made for rig 'moab'" in err and len(err.splitlines()) == 1
    code = eval_main(["--policy", "default", "--rig", "moab", "--scenarios", "nominal",
                      "--episodes", "1", "--no-progress", "--no-figures",
                      "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "made for rig 'rig'" in err and len(err.splitlines()) == 1


def test_eval_runs_moab_pid_on_the_moab_task(tmp_path: Path,
                                             capsys: pytest.CaptureFixture) -> None:
    code = eval_main(["--policy", "moab-pid", "--rig", "moab", "--scenarios", "moab-task",
                      "--episodes", "1", "--no-progress", "--no-figures",
                      "--out", str(tmp_path / "out")])
    assert code == 0
    assert "| moab-pid | moab-task |" in capsys.readouterr().out
    assert (tmp_path / "out" / "moab-pid_moab_moab-task.json").is_file()


def test_bad_rig_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    code = eval_main(["--rig", "nosuchrig", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "nosuchrig" in err and len(err.splitlines()) == 1
