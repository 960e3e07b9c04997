"""``ballplate-device-sim`` (also ``python -m ballplate.simulated.device_sim``): the
simulated device on a pseudo-terminal, served until it is stopped.

The options are :class:`~ballplate.simulated.device_sim.config.DeviceSimConfig`'s fields
and, in their own group, its :class:`~ballplate.simulated.device_sim.config.FaultConfig`'s;
each option's type, default and help come from the field (flag names from the field's
``metadata["flag"]``, else the field's name). ``--config-json`` gives the whole configuration at
once (what :func:`~ballplate.simulated.device_sim.handle.start_device_sim` passes), and
the options given beside it change it. The process prints one JSON line on stdout (the device
path, its link, the control socket, the world-state file and the baud rate), then serves.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import signal
import types
import typing
from typing import Any

from ballplate.simulated.device_sim.config import DeviceSimConfig
from ballplate.simulated.device_sim.server import DeviceSim

__all__ = ["main", "parse_config"]


def _add_field_options(parser: argparse.ArgumentParser | argparse._ArgumentGroup,
                       cls: type) -> list[tuple[str, type]]:
    """One option per field of the dataclass ``cls`` (``dest``: the field's name; absent from
    the namespace unless given); returns the fields that are configs of their own, unadded."""
    from ballplate.fielddoc import field_help

    hints = typing.get_type_hints(cls)
    nested = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            nested.append((f.name, hint))
            continue
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        kind = options[0] if typing.get_origin(hint) in (typing.Union, types.UnionType) else hint
        flag = f.metadata.get("flag", "--" + f.name.replace("_", "-"))
        text = field_help(cls, f.name)
        kwargs: dict[str, Any] = {"dest": f.name, "default": argparse.SUPPRESS}
        if kind is bool:
            default = f.default
            kwargs["action"] = "store_false" if default else "store_true"
            if default:
                text = f"turn off {f.name}: {text}"
        elif typing.get_origin(kind) is tuple:
            items = typing.get_args(kind)
            kwargs.update(type=items[0], nargs=len(items))
        else:
            kwargs["type"] = kind
        if kind is not bool and "choices" not in f.metadata:
            kwargs["metavar"] = flag.lstrip("-").replace("-", "_").upper()
        kwargs.update({k: f.metadata[k] for k in ("metavar", "choices") if k in f.metadata})
        parser.add_argument(flag, help=text, **kwargs)
    return nested


def _parser() -> argparse.ArgumentParser:
    """The command's options: ``--config-json``, the device's fields, then a group per nested
    config (the faults)."""
    p = argparse.ArgumentParser(
        prog="ballplate-device-sim",
        description="Simulated ballplate device on a pseudo-terminal: the firmware's state "
                    "machine and watchdog, servo dynamics, wire time and the plate physics. "
                    "Prints a JSON line with the device path, then serves until killed.")
    p.add_argument("--config-json", metavar="JSON",
                   help="the whole configuration as one JSON object (the fields of "
                        "DeviceSimConfig, faults nested, absent ones at their defaults; what "
                        "start_device_sim passes); the other options given change it")
    for name, cls in _add_field_options(p, DeviceSimConfig):
        _add_field_options(p.add_argument_group(name), cls)
    return p


def parse_config(argv: list[str] | None) -> DeviceSimConfig:
    """The configuration the command line ``argv`` asks for (``--config-json``, then the other
    options on top of it).

    Raises:
        ValueError: a bad ``--config-json`` or a field out of range (named).
    """
    given = vars(_parser().parse_args(argv))
    text = given.pop("config_json", None)
    config = DeviceSimConfig.from_json(text) if text is not None else DeviceSimConfig()
    nested = {}
    for f in dataclasses.fields(config):
        inner = getattr(config, f.name)
        if dataclasses.is_dataclass(inner):
            names = {g.name for g in dataclasses.fields(inner)}
            nested[f.name] = dataclasses.replace(
                inner, **{k: given.pop(k) for k in list(given) if k in names})
    return dataclasses.replace(config, **nested, **given)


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
