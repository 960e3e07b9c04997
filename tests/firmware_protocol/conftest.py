"""The device backends every device test runs against: the Python port of the firmware's logic
and the firmware itself, built for an ATmega328P and run on simavr (skipped, with the packages
to install, where the AVR toolchain or simavr is missing)."""

from __future__ import annotations

import pytest

from ballplate.simulated.avr import missing_tools

_MISSING = missing_tools()

BACKENDS = [
    pytest.param("python", id="python"),
    pytest.param("avr", id="avr",
                 marks=pytest.mark.skipif(_MISSING is not None, reason=_MISSING or "")),
]
"""Parametrise a test with ``@pytest.mark.parametrize("backend", BACKENDS)``."""


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> str:
    """The device backend of this run of the test ("python" or "avr")."""
    return request.param
