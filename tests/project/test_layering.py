"""The floors of docs/architecture.md, held by walking every import of every module.

Each room (a package under the ``ballplate`` import root) sits on a floor; a module may import its
own room and the rooms of lower floors, never a room of its own floor or above. Imports inside
functions count the same as those at the top of a module (a lazy import still runs on a rig), and
so do ``TYPE_CHECKING`` blocks (a type that names a room above is an arrow too). The rig path
(ground, protocol, calibration, deploy) also never imports torch, pybullet, gymnasium or Ray
(SciPy only where installed: the LQR solves its Riccati equation in numpy without it).
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

FLOORS: dict[str, int] = {
    "ground": 0,
    "firmware_protocol": 1,
    "calibration": 2,
    "deploy": 3,
    "sim": 3,
    "identify": 4,
    "training": 5,
    "simulated": 6,
}
"""Room -> floor (docs/architecture.md draws them). Rooms on one floor never import each other."""

FOLDERS: dict[str, str] = {
    "ground": "ballplate",
    "firmware_protocol": "firmware_protocol",
    "calibration": "calibration",
    "deploy": "deploy",
    "sim": "sim",
    "identify": "identify",
    "training": "training",
    "simulated": "simulated",
}
"""Room -> its folder at the repository's top level (``pyproject.toml``'s package-dir)."""

RIG_PATH = ("ground", "firmware_protocol", "calibration", "deploy")
"""The rooms a Raspberry Pi runs with only numpy, OpenCV, onnxruntime and pyserial."""

RIG_FORBIDDEN = ("torch", "pybullet", "gymnasium", "ray", "stable_baselines3")
"""Third-party packages the rig path never imports, not even lazily."""


def room_of(module: str) -> str | None:
    """The room of a ``ballplate.*`` module name (None outside ``ballplate``)."""
    parts = module.split(".")
    if parts[0] != "ballplate":
        return None
    if len(parts) > 1 and parts[1] in FLOORS and parts[1] != "ground":
        return parts[1]
    return "ground"


def modules(room: str) -> Iterator[tuple[str, Path]]:
    """``(module name, path)`` of every Python file of a room."""
    folder = ROOT / FOLDERS[room]
    for path in sorted(folder.rglob("*.py")):
        rel = path.relative_to(folder).with_suffix("")
        parts = [p for p in rel.parts if p != "__init__"]
        prefix = "ballplate" if room == "ground" else f"ballplate.{room}"
        yield ".".join([prefix, *parts]), path


def imports(path: Path, module: str) -> Iterator[tuple[int, str]]:
    """``(line, imported module)`` for every import statement in a file, wherever it stands.

    ``from X import name`` yields ``X.name`` too when ``name`` is a module of a room (``from
    ballplate import simulated``); relative imports are resolved against ``module``.
    """
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            yield node.lineno, base
            for alias in node.names:
                yield node.lineno, f"{base}.{alias.name}"


def violations(room: str) -> list[str]:
    """Every import of a room that runs up a floor, sideways, or (on the rig path) to a
    forbidden third-party package, as ``path:line: module -> target (why)``."""
    found = []
    floor = FLOORS[room]
    for module, path in modules(room):
        for line, target in imports(path, module):
            where = f"{path.relative_to(ROOT)}:{line}: {module} -> {target}"
            top = target.split(".")[0]
            if room in RIG_PATH and top in RIG_FORBIDDEN:
                found.append(f"{where} (the rig path never imports {top})")
                continue
            other = room_of(target)
            if other is None or other == room:
                continue
            if FLOORS[other] > floor:
                found.append(f"{where} (up from floor {floor} to {other} on {FLOORS[other]})")
            elif FLOORS[other] == floor:
                found.append(f"{where} (sideways: {room} and {other} share floor {floor})")
    return found


@pytest.mark.parametrize("room", list(FLOORS))
def test_no_import_runs_up_a_floor(room: str) -> None:
    found = violations(room)
    assert not found, "imports against the floors of docs/architecture.md:\n" + "\n".join(found)


def test_every_room_is_a_package_of_the_install() -> None:
    text = (ROOT / "pyproject.toml").read_text()
    for room, folder in FOLDERS.items():
        name = "ballplate" if room == "ground" else f"ballplate.{room}"
        assert f'"{name}" = "{folder}"' in text, f"{name} is not mapped to {folder}/"


def test_the_walk_finds_imports_inside_functions_and_planted_arrows(tmp_path: Path) -> None:
    # The test must be able to fail: a module of deploy importing the renderer inside a function,
    # and one of the ground floor importing deploy at the top, are both caught.
    planted = {"deploy": "def f():\n    from ballplate.simulated.render import Scene\n",
               "ground": "from ballplate.deploy import cli\n",
               "sim": "import ballplate.deploy.loop\n",
               "calibration": "def g():\n    import torch\n"}
    for room, source in planted.items():
        folder = tmp_path / FOLDERS[room]
        folder.mkdir()
        (folder / "planted.py").write_text(source)
    global ROOT
    saved = ROOT
    ROOT = tmp_path
    try:
        caught = {room: violations(room) for room in planted}
    finally:
        ROOT = saved
    assert "up from floor 3 to simulated" in caught["deploy"][0]
    assert "up from floor 0 to deploy" in caught["ground"][0]
    assert "sideways: sim and deploy" in caught["sim"][0]
    assert "never imports torch" in caught["calibration"][0]


def test_the_rig_path_loads_without_the_simulator_in_a_fresh_interpreter() -> None:
    # Importing every module of the rig path pulls in none of the rooms above it.
    import subprocess

    names = [m for room in RIG_PATH for m, _ in modules(room) if not m.endswith("__main__")]
    code = ("import sys\n"
            f"for name in {names!r}:\n"
            "    __import__(name)\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
            f"{RIG_FORBIDDEN!r} or m.startswith(('ballplate.sim.', 'ballplate.training', "
            "'ballplate.simulated', 'ballplate.identify')) or m == 'ballplate.sim')\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_no_import_circle_between_modules() -> None:
    # Module-level imports (TYPE_CHECKING blocks and imports inside functions run later and are
    # left out) form no circle: every module can be imported first.
    known = {m: p for room in FLOORS for m, p in modules(room)}
    graph: dict[str, set[str]] = {}
    for module, path in known.items():
        deps = set()
        for node in ast.parse(path.read_text()).body:
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or "", *(f"{node.module}.{a.name}" for a in node.names)])
            for name in names:
                while name and name not in known:
                    name = name.rpartition(".")[0]
                if name and name != module:
                    deps.add(name)
        graph[module] = deps
    state: dict[str, int] = {}
    path: list[str] = []
    circles: list[str] = []

    def visit(module: str) -> None:
        state[module] = 1
        path.append(module)
        for dep in sorted(graph[module]):
            if state.get(dep) == 1:
                circles.append(" -> ".join([*path[path.index(dep):], dep]))
            elif dep not in state:
                visit(dep)
        path.pop()
        state[module] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module)
    assert not circles, "import circles:\n" + "\n".join(circles)
