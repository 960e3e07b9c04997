"""Evaluation on Ray workers: a scenario set's episodes split across processes or machines.

    from ballplate.training.distributed import EvalPool, ray_session

    with ray_session(address=None, num_cpus=2), EvalPool("lqr", workers=2) as pool:
        result = pool.evaluate(make_scenarios("edge", 200, seed=0))

Each worker is a Ray actor that loads the controller once and runs parts of a set with
:func:`ballplate.sim.evaluate.run_episodes`, the same function a one-process evaluation runs.
An episode depends only on its scenario, so the merged results equal the one-process ones
episode by episode (same seeds, same numbers) on workers with the same software and CPU family.
A policy file is read here and sent to the workers as bytes, so cluster nodes need ballplate
installed but not the file.

Ray is the ``scale`` extra (``pip install 'ballplate[scale]'``); it is imported only when a pool
or session is made.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import socket
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ballplate.sim.evaluate import (
    EpisodeResult,
    EvalResult,
    EvaluationError,
    aggregate,
    default_feasibility,
    run_episodes,
)
from ballplate.sim.scenarios import ScenarioSet
from ballplate.training.loading import load_controller

__all__ = ["CHUNKS_PER_WORKER", "ControllerPayload", "EvalPool", "ScaleError", "import_ray",
           "ray_session"]

logger = logging.getLogger(__name__)

CHUNKS_PER_WORKER = 4
"""A set is cut into this many parts per worker; a worker that finishes early takes the next
part, so episodes of uneven length (drops end early) still keep every worker busy."""


class ScaleError(EvaluationError):
    """Ray is missing, or the Ray cluster cannot be reached or started."""


def import_ray() -> Any:
    """The ``ray`` module.

    Raises:
        ScaleError: Ray is not installed (the ``scale`` extra).
    """
    try:
        import ray
    except ImportError:
        raise ScaleError("Ray is not installed: install the 'scale' extra "
                         "(pip install 'ballplate[scale]')") from None
    return ray


@contextlib.contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[Any]:
    """Connect to the Ray cluster at ``address`` (or ``$RAY_ADDRESS``), or start a new local Ray
    (``num_cpus`` CPUs, no dashboard) when neither is given, and shut it down afterwards. A
    session that is already open in this process is used as it is and left open.

    Raises:
        ScaleError: Ray is missing, or no cluster answers at ``address``.
    """
    ray = import_ray()
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address:
        _probe(address)
    if ray.is_initialized():
        yield ray
        return
    try:
        if address:
            ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
        else:
            # Ray starts its workers at niceness +15 by default; on a shared machine that puts
            # the workers behind every other job (a 2-worker evaluation ran slower than one
            # worker in this process). Here they get the command's own priority.
            os.environ.setdefault("RAY_worker_niceness", "0")
            # "local": a new Ray of its own, even where 'ray start' runs one on this machine
            # (a bare ray.init() would join that and refuse num_cpus).
            ray.init(address="local", num_cpus=num_cpus, include_dashboard=False,
                     logging_level=logging.WARNING, log_to_driver=False)
    except (ConnectionError, ValueError, RuntimeError) as exc:
        where = f"the Ray cluster at {address!r}" if address else "a local Ray"
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ScaleError(f"cannot connect to {where}: {first}; start one with "
                         f"'ray start --head' and pass the address it prints") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def _probe(address: str, timeout_s: float = 10.0) -> None:
    """Fail fast when nothing listens at a ``host:port`` address (Ray itself retries for a
    minute or more); other forms (``auto``, ``ray://...``) go to Ray as they are."""
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or "/" in host:
        return
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise ScaleError(f"nothing answers at --address {address} ({exc.strerror or exc}); "
                         f"start the head with 'ray start --head' and pass the address it "
                         f"prints") from None


@dataclass(frozen=True)
class ControllerPayload:
    """What a worker needs to build the controller: its name or a policy file's bytes."""

    spec: str
    """``pid``, ``lqr`` or the policy file's path on this machine."""
    preset: str
    """Environment preset (for ``pid`` and ``lqr``)."""
    file_bytes: bytes | None = None
    """The policy file, when ``spec`` names one that exists here."""

    @classmethod
    def from_spec(cls, spec: str, preset: str = "rig") -> ControllerPayload:
        """Read the policy file ``spec`` if there is one (load errors come from the workers)."""
        path = Path(spec)
        data = path.read_bytes() if spec not in ("pid", "lqr") and path.is_file() else None
        return cls(spec, preset, data)

    def load(self, folder: Path) -> Any:
        """The controller, its policy file written into ``folder`` first."""
        if self.file_bytes is None:
            return load_controller(self.spec, self.preset)
        path = folder / Path(self.spec).name
        path.write_bytes(self.file_bytes)
        return load_controller(str(path), self.preset)


class _EpisodeWorker:
    """A Ray actor: one controller, loaded once, that runs parts of scenario sets."""

    def __init__(self) -> None:
        self._folder = tempfile.TemporaryDirectory(prefix="ballplate-eval-")
        self.controller: Any = None

    def load(self, payload: ControllerPayload) -> None:
        # A method, not __init__: Ray passes a method's exception on as it was raised.
        self.controller = payload.load(Path(self._folder.name))

    def run(self, config: Any, scenarios: list, check_feasibility: bool,
            keep_trajectories: int) -> tuple[list[EpisodeResult], list[dict[str, Any]]]:
        return run_episodes(self.controller, config, scenarios,
                            check_feasibility=check_feasibility,
                            keep_trajectories=keep_trajectories)


class EvalPool:
    """``workers`` Ray actors holding one controller; :meth:`evaluate` splits a set over them.

    Needs an open Ray session (:func:`ray_session`). Use it as a context manager, or call
    :meth:`close`, to free the actors.

    Raises:
        ScaleError: Ray is missing.
        EvaluationError, ValueError: the controller cannot be loaded (raised by the workers).
    """

    def __init__(self, controller: str, workers: int, preset: str = "rig") -> None:
        if not (isinstance(workers, int) and workers >= 1):
            raise ValueError(f"workers must be a positive integer, got {workers!r}")
        self.ray = import_ray()
        remote = self.ray.remote(num_cpus=1)(_EpisodeWorker)
        payload = self.ray.put(ControllerPayload.from_spec(controller, preset))
        self.workers = workers
        self.actors = [remote.remote() for _ in range(workers)]
        try:  # a controller that cannot load fails here, with the error it raised
            self._get([actor.load.remote(payload) for actor in self.actors])
        except BaseException:
            self.close()
            raise

    def evaluate(self, scenario_set: ScenarioSet, name: str, progress: bool = True,
                 check_feasibility: bool | None = None,
                 keep_trajectories: int = 10) -> EvalResult:
        """Every episode of ``scenario_set`` on the workers, merged as one evaluation would."""
        from ray.util import ActorPool

        if check_feasibility is None:
            check_feasibility = default_feasibility(scenario_set)
        scenarios = list(scenario_set.scenarios)
        size = max(1, math.ceil(len(scenarios) / (self.workers * CHUNKS_PER_WORKER)))
        chunks = [scenarios[i:i + size] for i in range(0, len(scenarios), size)]
        config = self.ray.put(scenario_set.config)
        results: list[EpisodeResult] = []
        trajectories: list[dict[str, Any]] = []
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(scenarios), unit="ep", file=sys.stderr,
                       desc=f"{name} on {scenario_set.name} ({self.workers} workers)")
        pool = ActorPool(self.actors)
        try:
            parts = pool.map_unordered(
                lambda actor, chunk: actor.run.remote(config, chunk, check_feasibility,
                                                      keep_trajectories), chunks)
            for part_results, part_trajectories in self._unwrap(parts):
                results.extend(part_results)
                trajectories.extend(part_trajectories)
                if bar is not None:
                    bar.update(len(part_results))
        finally:
            if bar is not None:
                bar.close()
        return aggregate(name, scenario_set, results, trajectories)

    def close(self) -> None:
        """Stop the workers."""
        for actor in self.actors:
            self.ray.kill(actor)
        self.actors = []

    def __enter__(self) -> EvalPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _get(self, refs: Any) -> Any:
        with self._cause():
            return self.ray.get(refs)

    def _unwrap(self, items: Iterator[Any]) -> Iterator[Any]:
        with self._cause():
            yield from items

    @contextlib.contextmanager
    def _cause(self) -> Iterator[None]:
        """Re-raise a worker's exception as itself, without Ray's remote traceback."""
        from ray.exceptions import RayActorError, RayTaskError

        try:
            yield
        except RayTaskError as exc:
            raise exc.cause from None
        except RayActorError as exc:
            raise ScaleError(f"an evaluation worker died: {str(exc).splitlines()[0]}") from None
