"""Every hyperparameter of the SAC trainer, in one typed, documented dataclass.

The defaults reproduce the original design (actor 8→256→256→4, twin critics 10→256→256→1, log-std
clipped to [-20, 2], tanh-squashed Gaussian, γ 0.99, τ 0.005, Adam 3e-4, batch 256, replay 1e6,
automatic entropy temperature) plus what makes it fast on a 2-core CPU (several environments,
update-to-data ratio, threads, ``torch.compile``) and what makes the policy robust (edge-biased
starts, initial velocities, a curriculum over the randomisation ranges).

This is the one declaration of each field: ``ballplate-train``'s flags and their help come from
it (:mod:`ballplate.training.cli`), and a child process (a seed of a parallel run, a sweep's
trial) gets its config as :meth:`SACConfig.to_dict`, not as a command line. A config comes from
defaults, then a JSON or TOML file (``--config FILE``), then command-line flags
(``--batch-size 128``), each overriding the one before.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ballplate.cpu import PRECISIONS
from ballplate.validation import check_field_types

__all__ = ["RESOLVED_KEY", "SACConfig", "load_config_file"]

RESOLVED_KEY = "resolved"
"""Key of a run's ``config.json`` that records what ``device`` and ``precision`` resolved to on
the machine that ran it, and that machine's CPU (written by the trainer, not a field)."""


@dataclass
class SACConfig:
    """Configuration of one SAC training run."""

    # --- run ---
    seed: int = 0
    """Seed of networks, replay sampling, exploration noise and the environments' episodes."""
    runs_dir: str = "runs"
    """Folder that holds the run folders."""
    run_name: str = ""
    """Name of the run folder; empty: ``<env_preset>_s<seed>_<UTC time>``."""
    seeds: tuple[int, ...] = ()
    """Train one run per seed, in parallel processes (``<run_name>_s<seed>``), and put the best
    seed's ``best_model.pth`` (by its held-out score) into ``<run_name>/``; empty: one run of
    ``seed``."""

    # --- environment ---
    env_id: str = "ballplate/BallPlate-v0"
    """Gymnasium id of the environment (registered by importing ``sim``)."""
    env_preset: str = "rig"
    """Preset of the environment (``seed``, ``rig``, ``nominal``; see ``ballplate.sim.config``)."""
    rig: str = ""
    """The rig to train on: a built-in rig (``rig``, ``rig-linkage``, ``seed``, ``moab``) or a
    rig file (docs/rigs.md); replaces ``env_preset`` (empty: the preset's rig)."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Extra keyword arguments for the environment constructor."""
    num_envs: int = 4
    """Environments stepped together; the actor acts on all of them in one batched call."""
    total_env_steps: int = 200_000
    """Environment steps (summed over all environments) to train for."""
    max_wall_s: float = 0.0
    """Training wall-time budget (s): the run stops before an iteration or a held-out evaluation
    would pass it, then evaluates, saves and (``ballplate-train``) exports as at its end, so the
    recorded ``train_wall_s`` never exceeds it; 0: no limit."""

    # --- networks ---
    hidden_sizes: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the actor and of each critic (ReLU between layers)."""
    log_std_min: float = -20.0
    """Lower clip of the actor's log standard deviation."""
    log_std_max: float = 2.0
    """Upper clip of the actor's log standard deviation."""
    obs_scale_fraction: float = 1.0
    """Networks see the observation divided by this fraction of its limits (plate half size
    for positions, velocity limit, tilt limit), so that typical values are of order one."""

    # --- SAC ---
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak factor of the target critics (fraction of the online weights taken per update)."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor."""
    critic_lr: float = 3e-4
    """Adam learning rate of the twin critics."""
    alpha_lr: float = 3e-4
    """Adam learning rate of the log entropy temperature."""
    adam_eps: float = 1e-8
    """Adam epsilon of all three optimisers."""
    batch_size: int = 256
    """Transitions per gradient update."""
    buffer_size: int = 1_000_000
    """Replay buffer capacity (transitions); preallocated."""
    learning_starts: int = 5_000
    """Environment steps of uniformly random actions before the first update."""
    utd_ratio: float = 1.0
    """Gradient updates per environment step (update-to-data ratio)."""
    initial_alpha: float = 1.0
    """Entropy temperature at the start."""
    target_entropy: float | None = None
    """Target entropy of the temperature update; None: −action_dim (the original used −4)."""
    mirror_augmentation: bool = False
    """Reflect each sampled transition through the plate's x and/or y axis at random
    (:mod:`ballplate.training.symmetry`). The physics, reward and randomisation ranges are symmetric
    under both mirrors, so a reflected transition is one the environment could have produced;
    it quadruples the data and pulls the policy's rest point onto the plate centre."""
    symmetric_policy: bool = False
    """The deterministic policy (periodic evaluation, ``best_model.pth``, the ONNX export)
    averages the actor over the plate's four mirror images, so its rest point is exactly the
    centre (``ballplate.training.sac.Actor``); the stochastic policy that explores is unchanged."""

    # --- policy form ---
    obs_contract: str = "ballplate-obs/1"
    """Observation the networks see: ``ballplate-obs/1`` (the 8 values) or ``ballplate-obs/2``
    (plus the previous command and the LQR's position integrals,
    ``ballplate.observation.ObservationMemory``)."""
    lqr_residual: bool = False
    """Act ``LQR(s) + gate(s) · residual(s)`` (``ballplate.training.residual``): the learned part
    is a bounded residual on top of the preset's LQR; needs ``obs_contract = ballplate-obs/2``."""
    lqr_blend: bool = False
    """The deterministic policy (evaluation, ``best_model.pth``, export) is ``LQR(s) + gate(s) ·
    (π(s) − LQR(s))``: the learned policy π away from rest, handing over to the LQR as the ball
    comes to rest at the centre; training explores with π alone. Needs ``ballplate-obs/2``."""
    residual_bound_rad: float = 0.03
    """Largest residual per axis and step (radians)."""
    residual_gate_radius_m: float = 0.02
    """The residual fades out quadratically inside this distance from the centre..."""
    residual_gate_speed_mps: float = 0.1
    """... and below this ball speed (the gate is min(1, (d/r)² + (|v|/s)²))."""

    # --- speed ---
    device: str = "auto"
    """Where the update runs: ``auto`` (CUDA when available, else CPU), ``cpu`` or ``cuda``."""
    threads: int = 1
    """Torch intra-op threads (this machine has 2 cores shared by several jobs)."""
    compile: bool = True
    """Compile the whole update into one graph with ``torch.compile`` (15-25 s once per run)."""
    precision: str = "auto"
    """Arithmetic of the update's hidden layers: ``bf16`` (bfloat16 hidden-layer matmuls; output
    layers, weights and optimiser state stay float32, ``ballplate.training.sac.mlp``: ~1.5× the
    updates per second with AMX, ~9× slower where bfloat16 is emulated), ``float32``, or
    ``auto``: bf16 only on a CPU that computes it natively with AMX, float32 elsewhere (with
    AVX512_BF16 alone, without native bfloat16, on CUDA; ``ballplate.cpu.choose_precision``;
    the run logs which and why)."""

    # --- evaluation, logging, checkpoints ---
    eval_interval_steps: int = 20_000
    """Environment steps between evaluations on the held-out scenario set; 0: never."""
    eval_scenarios: str = "randomized,edge"
    """Scenario set(s) of the periodic evaluation, comma-separated; ``best_model.pth`` is the
    actor with the best mean success rate over them (ties: the higher mean return)."""
    eval_episodes: int = 20
    """Episodes per scenario set and periodic evaluation."""
    eval_seed: int = 2_000_003
    """Seed of the held-out evaluation episodes (keep it apart from the test seed)."""
    log_interval_steps: int = 2_000
    """Environment steps between rows of ``metrics.csv`` and refreshed curves."""
    checkpoint_interval_steps: int = 25_000
    """Environment steps between checkpoints; 0: only at the end and on Ctrl-C."""
    save_replay_buffer: bool = True
    """Store the replay buffer in checkpoints, so that a resumed run continues exactly."""

    # --- robustness beyond the original ---
    edge_start_fraction: float = 0.5
    """Fraction of training episodes started in the outer quarter of the plate."""
    start_speed_max_mps: float = 0.2
    """Largest initial ball speed of ordinary (not edge) training starts (any direction)."""
    edge_start_speed_max_mps: float = 0.3
    """Largest initial ball speed of edge training starts (any direction, outward included)."""
    curriculum_steps: int = 50_000
    """Environment steps over which randomisation ranges, edge fraction and start speed grow
    from ``curriculum_start_scale`` of their full value to all of it; 0: full from the start."""
    curriculum_start_scale: float = 0.25
    """Share of the full randomisation ranges at the start of the curriculum."""

    def __post_init__(self) -> None:
        # Types first (a quoted number or ``true`` as a number in a config file is refused with
        # the field's name), then ranges.
        check_field_types(self)
        if self.rig:
            if self.env_preset not in ("rig", self.rig):
                raise ValueError(f"SACConfig: give rig or env_preset, not both (rig = "
                                 f"{self.rig!r}, env_preset = {self.env_preset!r})")
            from ballplate.rigs import load_rig

            load_rig(self.rig)  # RigError (a ValueError) for an unknown rig or a bad file
            self.env_preset = self.rig
        self.hidden_sizes = tuple(int(h) for h in self.hidden_sizes)
        self.seeds = tuple(int(x) for x in self.seeds)
        if len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"SACConfig.seeds must not repeat a seed, got {self.seeds!r}")
        positive_ints = ("num_envs", "total_env_steps", "batch_size", "buffer_size", "threads",
                         "eval_episodes", "log_interval_steps")
        for name in positive_ints:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"SACConfig.{name} must be a positive integer, got {value!r}")
        non_negative_ints = ("learning_starts", "eval_interval_steps",
                             "checkpoint_interval_steps", "curriculum_steps")
        for name in non_negative_ints:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"SACConfig.{name} must be an integer >= 0, got {value!r}")
        if not self.hidden_sizes or any(h < 1 for h in self.hidden_sizes):
            raise ValueError(f"SACConfig.hidden_sizes must be positive widths, "
                             f"got {self.hidden_sizes!r}")
        for name in ("actor_lr", "critic_lr", "alpha_lr", "adam_eps", "initial_alpha",
                     "utd_ratio", "obs_scale_fraction"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"SACConfig.{name} must be a positive finite number, "
                                 f"got {value!r}")
        for name in ("gamma", "tau"):
            value = getattr(self, name)
            if not (0.0 < value <= 1.0):
                raise ValueError(f"SACConfig.{name} must lie in (0, 1], got {value!r}")
        if not (math.isfinite(self.max_wall_s) and self.max_wall_s >= 0):
            raise ValueError(f"SACConfig.max_wall_s must be >= 0, got {self.max_wall_s!r}")
        if self.obs_contract not in ("ballplate-obs/1", "ballplate-obs/2"):
            raise ValueError(f"SACConfig.obs_contract must be 'ballplate-obs/1' or "
                             f"'ballplate-obs/2', got {self.obs_contract!r}")
        if self.lqr_residual and self.lqr_blend:
            raise ValueError("SACConfig.lqr_residual and lqr_blend exclude each other")
        if self.lqr_blend and self.obs_contract != "ballplate-obs/2":
            raise ValueError("SACConfig.lqr_blend needs obs_contract = 'ballplate-obs/2' "
                             "(the LQR's previous command and integral)")
        if self.lqr_residual and self.obs_contract != "ballplate-obs/2":
            raise ValueError("SACConfig.lqr_residual needs obs_contract = 'ballplate-obs/2' "
                             "(the LQR's previous command and integral)")
        for name in ("residual_bound_rad", "residual_gate_radius_m", "residual_gate_speed_mps"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"SACConfig.{name} must be a positive finite number, "
                                 f"got {value!r}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"SACConfig.precision must be one of {', '.join(PRECISIONS)}, "
                             f"got {self.precision!r}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"SACConfig.device must be 'auto', 'cpu' or 'cuda', "
                             f"got {self.device!r}")
        if not self.eval_scenarios.strip():
            raise ValueError("SACConfig.eval_scenarios must name at least one scenario set")
        for name in ("edge_start_fraction", "curriculum_start_scale"):
            value = getattr(self, name)
            if not (0.0 <= value <= 1.0):
                raise ValueError(f"SACConfig.{name} must lie in [0, 1], got {value!r}")
        for name in ("start_speed_max_mps", "edge_start_speed_max_mps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"SACConfig.{name} must be a finite number >= 0, got {value!r}")
        if not self.log_std_min < self.log_std_max:
            raise ValueError(f"SACConfig.log_std_min ({self.log_std_min!r}) must be below "
                             f"log_std_max ({self.log_std_max!r})")
        if self.target_entropy is not None and not math.isfinite(self.target_entropy):
            raise ValueError(f"SACConfig.target_entropy must be finite or None, "
                             f"got {self.target_entropy!r}")
        if self.batch_size > self.buffer_size:
            raise ValueError(f"SACConfig.batch_size ({self.batch_size}) must not exceed "
                             f"buffer_size ({self.buffer_size})")
        if not isinstance(self.env_kwargs, dict):
            raise ValueError(f"SACConfig.env_kwargs must be a mapping, got {self.env_kwargs!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (tuples as lists)."""
        d = dataclasses.asdict(self)
        d["hidden_sizes"] = list(self.hidden_sizes)
        d["seeds"] = list(self.seeds)
        return d

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> SACConfig:
        """Build from a mapping; unknown keys are an error that names them.

        A saved run's ``config.json`` also holds ``resolved`` (what ``auto`` became on the
        machine that ran it), which is not a field and is left out; an older run's
        ``bf16_matmuls`` becomes ``precision`` (``bf16`` or ``float32``, as it ran).
        """
        values = {k: v for k, v in values.items() if k != RESOLVED_KEY}
        if "bf16_matmuls" in values and "precision" not in values:
            values["precision"] = "bf16" if values.pop("bf16_matmuls") is True else "float32"
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown SACConfig field(s) {unknown}; known fields: "
                             f"{sorted(known)}")
        return cls(**values)


def load_config_file(path: str | Path) -> dict[str, Any]:
    """Read a JSON (``.json``) or TOML (``.toml``) file of SACConfig fields.

    Raises:
        FileNotFoundError: ``path`` is not a file.
        ValueError: not valid JSON or TOML, another suffix, or not a table of fields.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"config file {path} does not exist")
    text = path.read_text()
    if path.suffix == ".toml":
        import tomllib

        try:
            values = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"config file {path} is not valid TOML: {exc}") from exc
    elif path.suffix == ".json":
        try:
            values = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"config file {path} is not valid JSON: {exc}") from exc
    else:
        raise ValueError(f"config file {path} must end in .json or .toml")
    if not isinstance(values, dict):
        raise ValueError(f"config file {path} must hold a table of fields, got {type(values)}")
    return values
