"""``python -m ballplate.deploy.demo``: the same as ``ballplate-demo``."""

from __future__ import annotations

import sys

from ballplate.deploy.demo.cli import main

if __name__ == "__main__":
    sys.exit(main())
