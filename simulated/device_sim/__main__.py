"""``ballplate-device-sim`` (also ``python -m ballplate.simulated.device_sim``): the
simulated device on a pseudo-terminal, served until it is stopped.

The options are :class:`~ballplate.simulated.device_sim.config.DeviceSimConfig`'s fields
and, in their own group, its :class:`~ballplate.simulated.device_sim.config.FaultConfig`'s
(:mod:`ballplate.options`: each option's type, default and help come from the field, its flag
from the field's :func:`~ballplate.options.option` metadata, else the field's name).
``--config-json`` gives the whole configuration at once (what
:func:`~ballplate.simulated.device_sim.handle.start_device_sim` passes), and the options given
beside it change it. The process prints one JSON line on stdout (the device
path, its link, the control socket, the world-state file and the baud rate), then serves.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal

from ballplate.options import add_options, config_from_args
from ballplate.simulated.device_sim.config import DeviceSimConfig
from ballplate.simulated.device_sim.server import DeviceSim

__all__ = ["main", "parse_config"]

_SPELLING = {"every_field": True, "only_given": True}
"""Every field is an option; those given change ``--config-json``
(:func:`ballplate.options.add_options`)."""


def _parser() -> argparse.ArgumentParser:
    """The command's options: ``--config-json``, the device's fields, then a group per nested
    config (the faults), each given option changing the configuration (:mod:`ballplate.options`)."""
    p = argparse.ArgumentParser(
        prog="ballplate-device-sim",
        description="Simulated ballplate device on a pseudo-terminal: the firmware's state "
                    "machine and watchdog, servo dynamics, wire time and the plate physics. "
                    "Prints a JSON line with the device path, then serves until killed.")
    p.add_argument("--config-json", metavar="JSON",
                   help="the whole configuration as one JSON object (the fields of "
                        "DeviceSimConfig, faults nested, absent ones at their defaults; what "
                        "start_device_sim passes); the other options given change it")
    add_options(p, DeviceSimConfig, **_SPELLING)
    return p


def parse_config(argv: list[str] | None) -> DeviceSimConfig:
    """The configuration the command line ``argv`` asks for (``--config-json``, then the other
    options on top of it).

    Raises:
        ValueError: a bad ``--config-json`` or a field out of range (named).
    """
    args = _parser().parse_args(argv)
    base = (DeviceSimConfig.from_json(args.config_json) if args.config_json is not None
            else DeviceSimConfig())
    return config_from_args(DeviceSimConfig, args, base=base, **_SPELLING)


def _serve(argv: list[str] | None) -> int:
    config = parse_config(argv)
    sim = DeviceSim(config)
    signal.signal(signal.SIGTERM, lambda *_: sim.stop())
    signal.signal(signal.SIGINT, lambda *_: sim.stop())
    info = {"device": sim.device_path, "link": config.link_path, "control": config.control_path,
            "world_state": config.world_state_path, "baudrate": config.baudrate}
    print(json.dumps(info), flush=True)
    try:
        sim.run()
    finally:
        sim.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    """Console entry point of ``ballplate-device-sim`` (exit codes: 0 stopped, 2 bad input)."""
    from ballplate.command import run_command
    from ballplate.simulated.avr import AvrToolchainError

    usage: tuple[type[BaseException], ...] = (AvrToolchainError,)
    with contextlib.suppress(ImportError):
        from ballplate.calibration.errors import CalibrationError

        usage = (*usage, CalibrationError)
    return run_command("ballplate-device-sim", lambda: _serve(argv), usage_errors=usage)


if __name__ == "__main__":
    raise SystemExit(main())
