"""``python -m ballplate.simulated.demo``: the same as ``ballplate-demo``."""

from __future__ import annotations

import sys

from ballplate.simulated.demo.cli import main

if __name__ == "__main__":
    sys.exit(main())
