"""``ballplate-identify``: its two commands, the spellings of the last release, and bad input that
ends in one line and exit 2 (issue 21 item 5), never a traceback."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from ballplate.identify.cli import main
from tests.identify._runs import write_run

ROOT = Path(__file__).resolve().parents[2]


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and "\n" not in err, err
    return err


def test_help_lists_both_commands(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "excite" in out and "fit" in out
    with pytest.raises(SystemExit):
        main(["excite", "--help"])
    out = capsys.readouterr().out
    for flag in ("--port", "--calibration", "--camera", "--tilt-limit-deg", "--out"):
        assert flag in out
    with pytest.raises(SystemExit):
        main(["fit", "--help"])
    out = capsys.readouterr().out
    assert "RUN_DIR" in out and "-o FITTED_JSON" in out and "--no-progress" in out


def test_excite_with_a_missing_calibration_is_one_line(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    assert main(["excite", "--port", "loop://", "--calibration", str(tmp_path / "no.json"),
                 "--out", str(out)]) == 2
    err = _one_line(capsys)
    assert err.startswith("ballplate-identify: error:") and "no.json" in err
    assert not out.exists()


def test_the_old_fit_spelling_still_works_with_a_deprecation_line(tmp_path, capsys) -> None:
    run = write_run(tmp_path / "run", cycles=200)
    out = tmp_path / "fitted.json"
    assert main([str(run), "-o", str(out), "--no-progress"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2 and "Traceback" not in lines[1]
    assert "deprecated" in lines[0] and "ballplate-identify fit RUN_DIR" in lines[0]
    assert "too short" in lines[1]  # the same fit ran: it refuses the run as before
    # ... and the old long option as well
    assert main(["fit", str(run), "--output", str(out), "--no-progress"]) == 2
    assert "too short" in _one_line(capsys)


# --------------------------------------------------- issue 21 item 5: one line, not a traceback
def test_a_200_kb_csv_field_is_one_line(tmp_path, capsys) -> None:
    run = write_run(tmp_path / "run", cycles=200)
    rows = list(csv.reader((run / "telemetry.csv").open(newline="")))
    rows[5][rows[0].index("mode")] = "x" * 200_000
    with (run / "telemetry.csv").open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    out = tmp_path / "fitted.json"
    assert main(["fit", str(run), "-o", str(out), "--no-progress"]) == 2
    err = _one_line(capsys)
    assert "telemetry.csv" in err and "re-run" in err
    assert not out.exists()


def test_a_row_with_an_extra_field_is_one_line(tmp_path, capsys) -> None:
    run = write_run(tmp_path / "run", cycles=200)
    lines = (run / "excitation.csv").read_text().splitlines(keepends=True)
    lines[1] = lines[1].rstrip("\r\n") + ",an extra field\r\n"
    (run / "excitation.csv").write_text("".join(lines))
    assert main(["fit", str(run), "-o", str(tmp_path / "fitted.json"), "--no-progress"]) == 2
    assert "excitation.csv" in _one_line(capsys)


@pytest.mark.parametrize(("text", "message"), [
    ("[" * 200_000, "nested too deeply"),
    ('{"schema": "ballplate-excitation", "completed": true, "tilt_limit_rad": '
     + "9" * 5001 + "}", "number too long"),
    ('{"schema": "ballplate-excitation", "completed": true, "tilt_limit_rad": {"a": [1]}}',
     "tilt_limit_rad must be a positive number"),
    ('{"schema": "ballplate-excitation", "completed": true, "rolling_factor": 1e999}',
     "rolling_factor must be a positive number"),
])
def test_a_broken_excitation_json_is_one_line(tmp_path, capsys, text, message) -> None:
    run = write_run(tmp_path / "run", cycles=200)
    (run / "excitation.json").write_text(text)
    out = tmp_path / "fitted.json"
    assert main(["fit", str(run), "-o", str(out), "--no-progress"]) == 2
    err = _one_line(capsys)
    assert message in err and "excitation.json" in err
    assert not out.exists()


@pytest.mark.parametrize("output", ["/proc/x", "/proc/nowhere/x.json"])
def test_an_output_that_cannot_be_written_is_refused_before_the_fit(tmp_path, capsys,
                                                                    output) -> None:
    # The run would fit long enough to be refused for what it is ("too short"): the output is
    # checked first, so the message is about the output, and no time goes into the fit.
    run = write_run(tmp_path / "run", cycles=200)
    assert main(["fit", str(run), "-o", output, "--no-progress"]) == 2
    err = _one_line(capsys)
    assert "/proc" in err and "too short" not in err


def test_a_folder_or_a_symlink_as_output_is_refused(tmp_path, capsys) -> None:
    run = write_run(tmp_path / "run", cycles=200)
    assert main(["fit", str(run), "-o", str(tmp_path), "--no-progress"]) == 2
    assert "is a folder" in _one_line(capsys)
    link = tmp_path / "link.json"
    link.symlink_to(tmp_path / "elsewhere.json")
    assert main(["fit", str(run), "-o", str(link), "--no-progress"]) == 2
    assert "symbolic link" in _one_line(capsys)
    assert not (tmp_path / "elsewhere.json").exists()


# ------------------------------------------------------------ ballplate-deploy --excite (old)
def test_deploy_excite_hands_over_to_identify_excite(tmp_path, capfd) -> None:
    # deploy never imports identification (a floor above it): --excite runs the new command
    # as a process of its own, with the options the two share.
    from ballplate.deploy.cli import main as deploy_main

    out = tmp_path / "run"
    code = deploy_main(["--excite", "--port", "loop://", "--calibration",
                        str(tmp_path / "no.json"), "--period-ms", "25", "--policy", "lqr",
                        "--out", str(out)])
    err = capfd.readouterr().err.strip().splitlines()
    assert code == 2, err
    assert len(err) == 2 and "Traceback" not in "".join(err)
    assert err[0].startswith("ballplate-deploy: deprecated: --excite")
    assert "ballplate-identify excite" in err[0]
    assert err[1].startswith("ballplate-identify: error:") and "no.json" in err[1]
    assert not out.exists()


def test_deploy_excite_bad_options_stay_deploys_one_line(tmp_path, capfd) -> None:
    # An option out of range is refused by deploy's own parser, before any hand-over.
    from ballplate.deploy.cli import main as deploy_main

    with pytest.raises(SystemExit) as exc:
        deploy_main(["--excite", "--port", "loop://", "--calibration", "sim",
                     "--period-ms", "0.1", "--out", str(tmp_path / "run")])
    assert exc.value.code == 2
    err = capfd.readouterr().err
    assert "--period-ms" in err and "ballplate-identify" not in err


def test_the_command_runs_as_a_module_and_is_the_installed_script(tmp_path) -> None:
    # ``python -m`` is how ballplate-deploy --excite starts it.
    run = write_run(tmp_path / "run", cycles=200)
    done = subprocess.run([sys.executable, "-m", "ballplate.identify.cli", "fit", str(run),
                           "--no-progress"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2, done.stderr
    assert "too short" in done.stderr and "Traceback" not in done.stderr
    assert done.stdout == ""
    scripts = (ROOT / "pyproject.toml").read_text()
    assert 'ballplate-identify = "ballplate.identify.cli:main"' in scripts
