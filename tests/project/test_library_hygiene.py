"""Library code logs instead of printing (only commands print) and draws its figures without
touching matplotlib's global state."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("sim", "training", "deploy", "calibration", "firmware_protocol")


def _library_files() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")
                  if "firmware" not in p.relative_to(ROOT / pkg).parts[:1])


def _prints_outside_commands(path: Path) -> list[str]:
    """print() calls not inside a command's function (``main``, its body ``_run``/``_serve``,
    a ``*_main`` of a sub-mode or a ``_cmd_*`` handler)."""
    found = []

    def visit(node: ast.AST, in_command: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inside = in_command
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                inside = (in_command or child.name in ("main", "_run", "_serve")
                          or child.name.startswith("_cmd_") or child.name.endswith("_main"))
            if (isinstance(child, ast.Call) and isinstance(child.func, ast.Name)
                    and child.func.id == "print" and not in_command):
                found.append(f"{path.relative_to(ROOT)}:{child.lineno}")
            visit(child, inside)

    visit(ast.parse(path.read_text()), False)
    return found


def test_only_commands_print() -> None:
    assert [hit for p in _library_files() for hit in _prints_outside_commands(p)] == []


def test_no_library_code_uses_pyplot_or_switches_the_backend() -> None:
    offenders = []
    for path in _library_files():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module == "matplotlib" and any(
                    a.name == "pyplot" for a in node.names):
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno} pyplot")
            if isinstance(node, ast.Import) and any(a.name == "matplotlib.pyplot"
                                                    for a in node.names):
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno} pyplot")
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "use" and isinstance(node.func.value, ast.Name)
                    and node.func.value.id == "matplotlib"):
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno} matplotlib.use")
    assert offenders == []


def test_figures_leave_the_users_backend_and_pyplot_alone(tmp_path: Path) -> None:
    code = f"""
import sys, csv
import matplotlib
matplotlib.use("svg")
import numpy as np
from ballplate.deploy.telemetry import plot_telemetry
from ballplate.training.train import plot_curves, METRIC_FIELDS
n = 20
cols = {{"t_s": np.arange(n) * 0.02, "u_m": np.linspace(0.1, 0, n), "v_m": np.zeros(n),
        "tilt_x_rad": np.zeros(n), "tilt_y_rad": np.zeros(n), "compute_ms": np.ones(n)}}
paths = plot_telemetry(cols, {str(tmp_path)!r}, 0.15)
with open({str(tmp_path / "metrics.csv")!r}, "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=METRIC_FIELDS)
    w.writeheader()
    for i in range(3):
        w.writerow({{k: i for k in METRIC_FIELDS}})
plot_curves(__import__("pathlib").Path({str(tmp_path / "metrics.csv")!r}),
            __import__("pathlib").Path({str(tmp_path / "curves.png")!r}))
assert matplotlib.get_backend() == "svg", matplotlib.get_backend()
assert "matplotlib.pyplot" not in sys.modules
print(len(paths))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "3"
    for name in ("trajectory.png", "tilt.png", "latency_hist.png", "curves.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
