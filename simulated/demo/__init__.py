"""``ballplate-demo``: the whole toolkit in the loop, without hardware.

- :mod:`~ballplate.simulated.demo.config`: :class:`DemoConfig`, what the demo runs (its options);
- :mod:`~ballplate.simulated.demo.starts`: where the balls are dropped, and the physics each start
  gives the simulated device;
- :mod:`~ballplate.simulated.demo.truth`: the simulator's ground truth as the loop's camera read it,
  and the diagnostic locator that feeds it to the loop;
- :mod:`~ballplate.simulated.demo.compare`: each ball scored with the evaluation's definitions
  (:mod:`ballplate.sim.scoring`), the same starts in pure simulation, the two paired;
- :mod:`~ballplate.simulated.demo.run`: :func:`run_demo`, the simulated device and the deploy loop,
  ball after ball;
- :mod:`~ballplate.simulated.demo.cli`: the command (``python -m ballplate.simulated.demo`` too).

The demo imports the simulator (it runs the device and the pure-simulation comparison), lazily;
the loop it drives is the deploy path, which does not.
"""

from __future__ import annotations

# The command's parser stays importable from here, where tests build it (``demo._parser()``).
from ballplate.simulated.demo.cli import _parser as _parser
from ballplate.simulated.demo.cli import main
from ballplate.simulated.demo.compare import paired_outcomes, score_ball, sim_episodes
from ballplate.simulated.demo.config import DemoConfig
from ballplate.simulated.demo.run import run_demo
from ballplate.simulated.demo.starts import demo_starts, device_episode
from ballplate.simulated.demo.truth import TruthLocator

__all__ = ["DemoConfig", "TruthLocator", "demo_starts", "device_episode", "main",
           "paired_outcomes", "run_demo", "score_ball", "sim_episodes"]
