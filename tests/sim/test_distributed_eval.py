"""``ballplate-eval --workers N``: the same episodes, the same numbers, on Ray workers."""

from __future__ import annotations

import json
import sys

import pytest

from ballplate.sim.evaluate import evaluate
from ballplate.sim.scenarios import make_scenarios
from ballplate.training.evaluate import main
from ballplate.training.loading import load_controller

from .._ray import local_ray as _local_ray

local_ray = pytest.fixture(scope="module")(_local_ray)


def _without_command(path) -> dict:
    data = json.loads(path.read_text())
    data.pop("command")
    return data


def test_two_workers_match_one_worker_episode_by_episode(local_ray, tmp_path, capsys) -> None:
    # edge: drops end episodes early (uneven parts) and the braking oracle runs in the workers
    common = ["--controller", "lqr", "--scenarios", "edge", "randomized", "--episodes", "10",
              "--seed", "5", "--no-progress", "--no-figures"]
    assert main([*common, "--out", str(tmp_path / "one")]) == 0
    assert main([*common, "--out", str(tmp_path / "two"), "--workers", "2",
                 "--address", local_ray]) == 0
    for name in ("lqr_rig_edge.json", "lqr_rig_randomized.json"):
        one, two = _without_command(tmp_path / "one" / name), _without_command(
            tmp_path / "two" / name)
        assert [e["index"] for e in two["episode_results"]] == list(range(10))
        assert one["episode_results"] == two["episode_results"]  # seeds, steps, every number
        assert one["trajectories"] == two["trajectories"]
        assert one == two
    out = capsys.readouterr().out
    assert "| lqr | edge |" in out


def test_a_policy_file_is_sent_to_the_workers(local_ray) -> None:
    from ballplate.deploy.policy import default_policy_path
    from ballplate.training.distributed import EvalPool

    path = str(default_policy_path())
    scenario_set = make_scenarios("hard", 6, seed=1)
    local = evaluate(load_controller(path), scenario_set, progress=False, name="p")
    with EvalPool(path, workers=2) as pool:
        remote = pool.evaluate(scenario_set, name="p", progress=False)
    assert remote.episode_results == local.episode_results
    assert remote.to_dict() == local.to_dict()


def test_worker_errors_are_one_line(local_ray, tmp_path, capsys) -> None:
    assert main(["--controller", "mpc", "--workers", "2", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "policy must be 'default', 'pid', 'lqr', 'moab-pid' or a policy file" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert main(["--controller", str(tmp_path / "missing.onnx"), "--workers", "2",
                 "--no-progress"]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["--workers", "2", "--address", "127.0.0.1:9", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "nothing answers at --address 127.0.0.1:9" in err and len(err.splitlines()) == 1
    with pytest.raises(SystemExit) as exc:
        main(["--workers", "0"])
    assert exc.value.code == 2


def test_missing_ray_names_the_extra(monkeypatch) -> None:
    from ballplate.training.distributed import ScaleError, import_ray

    monkeypatch.setitem(sys.modules, "ray", None)  # what an install without the extra sees
    with pytest.raises(ScaleError, match=r"install the 'scale' extra"):
        import_ray()
