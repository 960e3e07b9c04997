"""One local Ray per test module: 2 CPUs, no dashboard, shut down after the module."""

from __future__ import annotations

import logging
from collections.abc import Iterator

import pytest


def local_ray() -> Iterator[str]:
    """Start a local Ray in this process and yield its address (for ``--address``)."""
    ray = pytest.importorskip("ray", reason="Ray is the 'scale' extra: pip install -e '.[scale]'")
    ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.WARNING,
             log_to_driver=False)
    try:
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()
