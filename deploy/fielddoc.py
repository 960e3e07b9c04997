"""Help text from the config dataclasses: moved to :mod:`ballplate.fielddoc` (every package's
commands use it, calibration's too, which must not import ``deploy``); re-exported here."""

from __future__ import annotations

from ballplate.fielddoc import field_docs, field_help

__all__ = ["field_docs", "field_help"]
