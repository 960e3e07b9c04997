"""A Debian arm64 root, run under qemu-user: the Raspberry Pi's 64-bit userland on this machine.

64-bit Raspberry Pi OS is Debian arm64; this builds the same userland without emulating its
installation, so that it is quick enough for CI:

1. ``mmdebstrap --variant=extract`` unpacks ``python3`` and the libraries it needs (no package
   scripts run, nothing is emulated; about 15 s);
2. ``python3 -m venv --without-pip`` in the root (emulated), and into its site-packages, from the
   host, the aarch64 wheels of the project's dependencies (``[project].dependencies`` of
   ``pyproject.toml``) and of its build requirements, downloaded by the host's pip for the root's
   Python version (``--platform manylinux_2_28_aarch64 --only-binary=:all:``): the wheels a Pi's
   pip would install, unpacked without emulation;
3. one emulated run imports them and draws a figure (Python's byte-code caches, matplotlib's font
   list), so later runs do not pay for it.

The finished root is cached in ``~/.cache/ballplate/arm64-root-<recipe hash>`` (outside the
repository; ``$XDG_CACHE_HOME`` is honoured): a change of the recipe (suite, packages, the
project's dependencies, this builder's version) builds a new one, an unchanged one is reused.
:func:`install_checkout` then installs ballplate itself with pip in the root, under qemu, from a
copy of the checkout, without network (``pip install --no-index --no-build-isolation .``: pip
checks that the dependencies are there and builds the package with the root's setuptools).
:func:`run_in_root` runs a command in it: a private mount namespace (``unshare``) with the host's
``/dev`` (pseudo-terminals included), a fresh ``/proc``, a private ``/tmp`` and the host folders
asked for at the same paths, then ``chroot``; aarch64 binaries run through binfmt_misc and
``qemu-aarch64-static``. The host's ``/sys`` is not mounted: onnxruntime's cpuinfo crashes under
qemu reading it (without it, it warns "cpuinfo_initialize failed" and runs).

Where qemu-aarch64 is not registered with binfmt_misc (a container without systemd-binfmt),
:func:`build_root` mounts binfmt_misc and registers it from qemu-user-static's
``/usr/lib/binfmt.d/qemu-aarch64.conf`` with the F flag: a change to the whole kernel's state, the
one systemd-binfmt makes at boot where it runs.

Needs root (chroot, mount namespaces, binfmt_misc), ``mmdebstrap`` and ``qemu-user-static``
(Debian packages of the same names), and the network to the Debian mirror and the Python package
index for the first build. :func:`missing_prerequisites` names what is missing.

    python tools/arm64_root.py build      # build or reuse; prints the root's folder
    python tools/arm64_root.py install    # and pip install this checkout into it
    python tools/arm64_root.py run -- /opt/ballplate/bin/python -c "import platform"
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import hashlib
import json
import logging
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger(__name__)

__all__ = ["ARM64_PYTHON", "ARM64_VENV", "Arm64Root", "Arm64RootUnavailableError", "build_root",
           "cache_dir", "host_cpu", "install_checkout", "missing_prerequisites", "recipe",
           "run_in_root"]

BUILDER_VERSION = 1
"""Bumped when the steps below change what a root holds (a new cache key)."""
SUITE = "trixie"
"""Debian 13, the base of the current Raspberry Pi OS."""
MIRROR = "http://deb.debian.org/debian"
DEB_PACKAGES = ("python3", "libstdc++6")
"""Extracted with their dependencies: the interpreter and its standard library, and the C++
runtime onnxruntime's and OpenCV's wheels link against."""
WHEEL_PLATFORMS = ("manylinux_2_28_aarch64", "manylinux_2_17_aarch64")
"""The wheel tags pip on a Pi accepts that PyPI's aarch64 wheels carry (glibc 2.41 in trixie)."""
EXTRA_WHEELS = ("pip",)
"""Besides the dependencies and the build requirements: pip, to install ballplate in the root."""
ARM64_VENV = "/opt/ballplate"
"""The virtual environment in the root (as a Pi user makes one: ``python3 -m venv``)."""
ARM64_PYTHON = f"{ARM64_VENV}/bin/python"
QEMU_BINFMT_CONF = Path("/usr/lib/binfmt.d/qemu-aarch64.conf")
BINFMT_DIR = Path("/proc/sys/fs/binfmt_misc")
_ENV = {"PATH": f"{ARM64_VENV}/bin:/usr/bin:/bin", "HOME": "/root", "LANG": "C.UTF-8"}
"""The whole environment of a command in the root (nothing of the host's: no PYTHONPATH, no
PYTHONDONTWRITEBYTECODE)."""
_WARMUP = """
import io, numpy, cv2, onnxruntime, serial, tqdm
from matplotlib.figure import Figure
fig = Figure(figsize=(2, 2)); ax = fig.subplots(); ax.plot([0, 1], [1, 0]); ax.set_title("t")
ax.set_xlabel("x (m)"); fig.savefig(io.BytesIO(), format="png")
print(numpy.__version__, cv2.__version__, onnxruntime.__version__, serial.__version__)
"""
_COPY_IGNORE = shutil.ignore_patterns(".git", ".venv", "build", "dist", "runs", "out",
                                      "*.egg-info", "__pycache__", ".pytest_cache", ".ruff_cache",
                                      ".hypothesis", "node_modules")


class Arm64RootUnavailableError(RuntimeError):
    """The root cannot be built or run here; the message names what is missing."""


@dataclass(frozen=True)
class Arm64Root:
    """A finished root (see the module docstring)."""

    path: Path
    """Its folder on the host."""
    python_version: str
    """Its Python, "3.13"."""
    qemu_version: str
    """The first line of ``qemu-aarch64-static --version`` ("" on an arm64 host)."""
    info: dict
    """``recipe.json``: the recipe, the wheels laid in, and how long the build took."""


def cache_dir() -> Path:
    """``~/.cache/ballplate`` (or under ``$XDG_CACHE_HOME``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ballplate"


def _native() -> bool:
    return platform.machine() in ("aarch64", "arm64")


def _pyproject(repo: Path) -> dict:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        try:
            import tomli as tomllib  # type: ignore[no-redef]
        except ModuleNotFoundError:
            raise Arm64RootUnavailableError("reading pyproject.toml needs Python 3.11 or the "
                                            "tomli package") from None
    with open(repo / "pyproject.toml", "rb") as f:
        return tomllib.load(f)


def recipe(repo: Path) -> dict:
    """Everything a root is made from; its hash names the cached root."""
    project = _pyproject(repo)
    return {"builder": BUILDER_VERSION, "suite": SUITE, "mirror": MIRROR,
            "deb_packages": list(DEB_PACKAGES), "wheel_platforms": list(WHEEL_PLATFORMS),
            "requirements": [*project["project"]["dependencies"],
                             *project["build-system"]["requires"], *EXTRA_WHEELS]}


def _binfmt_state() -> str | None:
    """None when aarch64 binaries run here (natively or registered with the F flag), else why
    not yet (fixable by :func:`_register_binfmt`) as a sentence."""
    if _native():
        return None
    entry = BINFMT_DIR / "qemu-aarch64"
    if not (BINFMT_DIR / "register").exists():
        return "binfmt_misc is not mounted"
    if not entry.exists():
        return "qemu-aarch64 is not registered with binfmt_misc"
    text = entry.read_text()
    if "enabled" not in text.splitlines()[0]:
        return "the binfmt_misc entry qemu-aarch64 is disabled"
    flags = next((line.split(":", 1)[1].strip() for line in text.splitlines()
                  if line.startswith("flags:")), "")
    if "F" not in flags:
        return (f"the binfmt_misc entry qemu-aarch64 lacks the F flag (flags {flags!r}): a chroot "
                f"cannot reach its interpreter")
    return None


def _tool(name: str) -> str:
    """The host's ``name`` with its full path (commands in the root get the root's PATH)."""
    path = os.pathsep.join([os.environ.get("PATH", ""), "/usr/sbin", "/sbin", "/usr/bin", "/bin"])
    return shutil.which(name, path=path) or name


def missing_prerequisites() -> str | None:
    """What this machine lacks to build and run the root, as one sentence; None when nothing."""
    if sys.platform != "linux":
        return f"the arm64 root needs Linux (this is {sys.platform})"
    if os.geteuid() != 0:
        return "the arm64 root needs root (chroot, mount namespaces, binfmt_misc)"
    missing = [tool for tool in ("mmdebstrap", "unshare", "chroot", "mount")
               if _tool(tool) == tool]
    if not _native() and shutil.which("qemu-aarch64-static") is None:
        missing.append("qemu-aarch64-static")
    if missing:
        packages = sorted({"mmdebstrap" if t == "mmdebstrap" else
                           "qemu-user-static" if t.startswith("qemu") else "util-linux"
                           for t in missing})
        return (f"{', '.join(missing)} not found (Debian packages: {' '.join(packages)}; "
                f"apt-get install {' '.join(packages)})")
    state = _binfmt_state()
    if state is not None and not QEMU_BINFMT_CONF.exists():
        return f"{state}, and {QEMU_BINFMT_CONF} (qemu-user-static's) is not there to register it"
    return None


def _register_binfmt() -> None:
    """Mount binfmt_misc and register qemu-aarch64 from qemu-user-static's binfmt.d file, with
    the F flag (the kernel opens the interpreter now, so a chroot need not contain it)."""
    state = _binfmt_state()
    if state is None:
        return
    if not (BINFMT_DIR / "register").exists():
        subprocess.run(["mount", "-t", "binfmt_misc", "binfmt_misc", str(BINFMT_DIR)],
                       check=True, capture_output=True)
    if not (BINFMT_DIR / "qemu-aarch64").exists():
        line = QEMU_BINFMT_CONF.read_text().splitlines()[0].strip()
        name, kind, offset, magic, mask, interpreter, flags = line[1:].split(":")
        if "F" not in flags:
            flags += "F"
        (BINFMT_DIR / "register").write_text(
            f":{name}:{kind}:{offset}:{magic}:{mask}:{interpreter}:{flags}")
        log.info("registered qemu-aarch64 with binfmt_misc (flags %s)", flags)
    state = _binfmt_state()
    if state is not None:
        raise Arm64RootUnavailableError(f"aarch64 binaries cannot run here: {state}")


def _reachable(url: str, timeout_s: float = 10.0) -> str | None:
    """None when ``url`` answers, else the error as text."""
    try:
        with urllib.request.urlopen(urllib.request.Request(url, method="HEAD"),
                                    timeout=timeout_s):
            return None
    except OSError as exc:
        return str(exc)


def _index_url() -> str:
    try:
        out = subprocess.run([sys.executable, "-m", "pip", "config", "get", "global.index-url"],
                             capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        out = None
    url = out.stdout.strip() if out is not None and out.returncode == 0 else ""
    return os.environ.get("PIP_INDEX_URL") or url or "https://pypi.org/simple/"


def _qemu_version() -> str:
    if _native():
        return ""
    out = subprocess.run(["qemu-aarch64-static", "--version"], capture_output=True, text=True)
    return out.stdout.splitlines()[0] if out.stdout else ""


def _run(argv: Sequence[str], what: str, timeout_s: float = 1800.0,
         **kwargs: object) -> subprocess.CompletedProcess:
    """Run a build step; a failure raises with the step's name and its last output lines."""
    try:
        done = subprocess.run(list(argv), capture_output=True, text=True, timeout=timeout_s,
                              **kwargs)  # type: ignore[call-overload]
    except subprocess.TimeoutExpired as exc:
        raise RuntimeError(f"{what} took longer than {timeout_s:.0f} s") from exc
    if done.returncode != 0:
        tail = "\n".join((done.stdout + done.stderr).strip().splitlines()[-15:])
        raise RuntimeError(f"{what} failed (exit {done.returncode}):\n{tail}")
    return done


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """One builder or installer at a time per cache folder (other test runs wait)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _load(path: Path) -> Arm64Root | None:
    try:
        info = json.loads((path / "recipe.json").read_text())
    except (OSError, ValueError):
        return None
    return Arm64Root(path, info["python_version"], _qemu_version(), info)


def build_root(repo: Path | None = None) -> Arm64Root:
    """The cached root of this recipe, built first when there is none.

    Raises:
        Arm64RootUnavailableError: a prerequisite is missing, or the Debian mirror or the package
            index cannot be reached for a first build (the message says which).
        RuntimeError: a build step failed (its output is in the message).
    """
    repo = Path(repo) if repo is not None else Path(__file__).resolve().parents[1]
    reason = missing_prerequisites()
    if reason is not None:
        raise Arm64RootUnavailableError(reason)
    want = recipe(repo)
    key = hashlib.sha256(json.dumps(want, sort_keys=True).encode()).hexdigest()[:16]
    final = cache_dir() / f"arm64-root-{key}"
    with _locked(cache_dir() / "arm64-root.lock"):
        _register_binfmt()
        found = _load(final)
        if found is not None:
            return found
        for url in (f"{MIRROR}/dists/{SUITE}/InRelease", _index_url().rstrip("/") + "/pip/"):
            error = _reachable(url)
            if error is not None:
                raise Arm64RootUnavailableError(
                    f"no network for the first build of the arm64 root: {url} does not answer "
                    f"({error})")
        work = Path(tempfile.mkdtemp(prefix=f"arm64-root-{key}.", dir=cache_dir()))
        try:
            info = _build(work / "root", want)
            (work / "root" / "recipe.json").write_text(json.dumps(info, indent=2) + "\n")
            shutil.rmtree(final, ignore_errors=True)
            os.replace(work / "root", final)
        finally:
            shutil.rmtree(work, ignore_errors=True)
        log.info("arm64 root built in %s", final)
        found = _load(final)
        assert found is not None
        return found


def _build(root: Path, want: dict) -> dict:
    timings = {}
    t0 = time.monotonic()
    _run(["mmdebstrap", "--variant=extract", "--arch=arm64", "--quiet",
          f"--include={','.join(DEB_PACKAGES)}", SUITE, str(root), MIRROR],
         "mmdebstrap (extract) of Debian arm64")
    for d in ("bin", "sbin", "lib"):  # merged /usr, as base-files' scripts would make it
        if not (root / d).exists():
            (root / d).symlink_to(f"usr/{d}")
    for d in ("proc", "sys", "dev", "root", "opt"):
        (root / d).mkdir(exist_ok=True)
    (root / "tmp").mkdir(exist_ok=True)
    (root / "tmp").chmod(0o1777)
    python = os.readlink(root / "usr/bin/python3")  # "python3.13"
    version = python.removeprefix("python")
    timings["extract_s"] = time.monotonic() - t0

    t = time.monotonic()
    run_in_root(root, ["/usr/bin/python3", "-m", "venv", "--without-pip", ARM64_VENV],
                timeout_s=1800, check=True)
    timings["venv_s"] = time.monotonic() - t

    t = time.monotonic()
    site = root / ARM64_VENV.lstrip("/") / "lib" / f"python{version}" / "site-packages"
    platforms = [f"--platform={p}" for p in WHEEL_PLATFORMS]
    _run([sys.executable, "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
          "--no-warn-conflicts", "--only-binary=:all:", *platforms,
          f"--python-version={version}", "--implementation=cp",
          f"--abi=cp{version.replace('.', '')}", f"--target={site}", *want["requirements"]],
         "pip install of the aarch64 wheels (on the host)")
    shutil.rmtree(site / "bin", ignore_errors=True)  # scripts with the host's interpreter
    wheels = {}
    for dist in sorted(site.glob("*.dist-info")):
        tags = [line.split(":", 1)[1].strip() for line in
                (dist / "WHEEL").read_text().splitlines() if line.startswith("Tag:")]
        wheels[dist.name.removesuffix(".dist-info")] = tags
    timings["wheels_s"] = time.monotonic() - t

    t = time.monotonic()
    done = run_in_root(root, [ARM64_PYTHON, "-c", _WARMUP], timeout_s=3600, check=True)
    timings["warmup_s"] = time.monotonic() - t
    timings["total_s"] = time.monotonic() - t0
    return {"recipe": want, "python_version": version, "qemu": _qemu_version(),
            "versions": done.stdout.strip(), "wheels": wheels, "build": timings,
            "host_cpu": host_cpu()}


def host_cpu() -> str:
    """This machine's CPU model (``lscpu``'s "Model name", from /proc/cpuinfo)."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def run_in_root(root: Arm64Root | Path, argv: Sequence[str], binds: Sequence[str | Path] = (),
                input_text: str | None = None, timeout_s: float = 600.0, check: bool = False,
                popen: bool = False, nice: bool = True
                ) -> subprocess.CompletedProcess | subprocess.Popen:
    """Run ``argv`` in the root (see the module docstring) with ``binds`` (host folders) at the
    same paths; returns the finished process (or, with ``popen``, the running one, stdout and
    stderr piped). ``nice``: at a lower priority (the emulated work shares the machine's cores).

    Raises:
        RuntimeError: ``check`` and the command failed (its output is in the message).
        subprocess.TimeoutExpired: it ran past ``timeout_s``.
    """
    path = Path(root.path if isinstance(root, Arm64Root) else root)
    mount, chroot, mkdir = _tool("mount"), _tool("chroot"), _tool("mkdir")
    lines = ["set -e", f'R="{path}"', f'{mount} --rbind /dev "$R/dev"',
             f'{mount} -t proc proc "$R/proc"', f'{mount} -t tmpfs -o mode=1777 tmpfs "$R/tmp"']
    for i, bind in enumerate(binds):
        host = os.path.realpath(bind)
        lines += [f'B{i}="{host}"', f'{mkdir} -p "$R$B{i}"', f'{mount} --bind "$B{i}" "$R$B{i}"']
    lines.append(f'exec {chroot} "$R" "$@"')
    cmd = [*([_tool("nice")] if nice else []), _tool("unshare"), "--mount", "--propagation",
           "private", _tool("sh"), "-c", "\n".join(lines), "sh", *argv]
    env = dict(_ENV)
    if popen:
        return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=env)
    done = subprocess.run(cmd, input=input_text, capture_output=True, text=True, env=env,
                          timeout=timeout_s, stdin=None if input_text is not None
                          else subprocess.DEVNULL)
    if check and done.returncode != 0:
        tail = "\n".join((done.stdout + done.stderr).strip().splitlines()[-20:])
        raise RuntimeError(f"{' '.join(argv)} failed in the arm64 root (exit {done.returncode})"
                           f":\n{tail}")
    return done


def install_checkout(root: Arm64Root, repo: Path) -> float:
    """``pip install .`` of a copy of the checkout ``repo`` into the root's venv, under qemu and
    without network; returns the seconds it took.

    Raises:
        RuntimeError: pip failed (a dependency missing from the root, a build error).
    """
    with _locked(cache_dir() / "arm64-root.lock"), \
            tempfile.TemporaryDirectory(prefix="ballplate-arm64-src-") as tmp:
        src = Path(tmp) / "ballplate"
        shutil.copytree(repo, src, ignore=_COPY_IGNORE, symlinks=True)
        t0 = time.monotonic()
        run_in_root(root, [ARM64_PYTHON, "-m", "pip", "install", "--quiet", "--no-index",
                           "--no-build-isolation", "--no-cache-dir",
                           "--disable-pip-version-check", str(src)],
                    binds=[tmp], timeout_s=1800, check=True)
        return time.monotonic() - t0


def main(argv: list[str] | None = None) -> int:
    """``python tools/arm64_root.py build | run -- CMD...``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="what", required=True)
    sub.add_parser("build", help="build the root (or find it cached); print its folder")
    install = sub.add_parser("install", help="build, then pip install this checkout into it")
    install.add_argument("--repo", default=str(Path(__file__).resolve().parents[1]))
    run = sub.add_parser("run", help="run a command in the root")
    run.add_argument("--bind", action="append", default=[], help="host folder to share")
    run.add_argument("command", nargs="+")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        t0 = time.monotonic()
        root = build_root()
        print(f"{root.path} ({time.monotonic() - t0:.1f} s; build {root.info['build']})",
              file=sys.stderr)
        if args.what == "install":
            print(f"installed in {install_checkout(root, Path(args.repo)):.1f} s",
                  file=sys.stderr)
        if args.what == "run":
            done = run_in_root(root, args.command, binds=args.bind, timeout_s=3600)
            sys.stdout.write(done.stdout)
            sys.stderr.write(done.stderr)
            return done.returncode
    except Arm64RootUnavailableError as exc:
        print(f"arm64_root: {exc}", file=sys.stderr)
        return 2
    print(root.path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
