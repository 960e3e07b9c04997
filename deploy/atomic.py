"""Atomic file writes for deploy and the commands built on it: :mod:`ballplate.atomic`, where
the one implementation lives (calibration and the protocol use it too, and must not import
deploy)."""

from ballplate.atomic import (
    OutputPathError,
    open_append,
    prepare_output_dir,
    save_figure_atomic,
    write_atomic,
    write_bytes_atomic,
    write_json_atomic,
    write_text_atomic,
)

__all__ = ["OutputPathError", "open_append", "prepare_output_dir", "save_figure_atomic",
           "write_atomic", "write_bytes_atomic", "write_json_atomic", "write_text_atomic"]
