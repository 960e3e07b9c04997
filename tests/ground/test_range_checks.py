"""``ballplate.validation.require_range``: the one range check of the configuration classes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ballplate.validation import range_text, require_positive, require_range


@pytest.mark.parametrize(("bounds", "inside", "outside"), [
    ({"lo": 0, "lo_open": True}, [1e-9, 3, 1e300], [0, -1, 0.0]),
    ({"lo": 0}, [0, 0.0, 2.5], [-1e-12, -3]),
    ({"lo": 0, "hi": 1, "lo_open": True}, [1e-9, 0.5, 1], [0, 1.0000001, -2]),
    ({"lo": 0, "hi": 1, "hi_open": True}, [0, 0.999], [1, 1.5]),
    ({"hi": 5}, [-1e9, 5], [5.1]),
    ({"lo": 1, "hi": 10, "integer": True}, [1, 10, np.int64(4)], [0, 11, 3.0, True]),
])
def test_values_inside_pass_and_values_outside_name_the_field_and_value(
        bounds: dict, inside: list, outside: list) -> None:
    for value in inside:
        require_range("Owner", "x_s", value, **bounds)
    for value in outside:
        with pytest.raises(ValueError, match=rf"^Owner\.x_s must be .*, got {value!r}"):
            require_range("Owner", "x_s", value, **bounds)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, "0.5", True, None, [1]])
def test_nan_infinity_strings_and_switches_are_never_in_range(value: object) -> None:
    with pytest.raises(ValueError, match=r"^Owner\.x must be a number in \[0, 1\], got "):
        require_range("Owner", "x", value, lo=0, hi=1)


def test_the_messages_read_as_the_hand_written_ones_did() -> None:
    with pytest.raises(ValueError) as caught:
        require_range("RenderConfig", "exposure_s", 0.5, lo=0, hi=0.1, unit="s")
    assert str(caught.value) == "RenderConfig.exposure_s must be a number in [0, 0.1] s, got 0.5"
    with pytest.raises(ValueError) as caught:
        require_range("", "period_s", -1, lo=0, lo_open=True)
    assert str(caught.value) == "period_s must be a positive finite number, got -1"
    with pytest.raises(ValueError) as caught:
        require_range("C", "n", "3", lo=1, integer=True)
    assert str(caught.value) == ("C.n must be an integer >= 1, got '3' (a string: write numbers "
                                 "and true/false without quotes)")
    assert range_text(lo=0) == "a finite number >= 0"
    assert range_text(lo=0, lo_open=True, integer=True) == "a positive integer"
    assert range_text(lo=-1, hi=1, lo_open=True, hi_open=True) == "a number in (-1, 1)"


def test_the_error_class_is_the_callers() -> None:
    class RigError(Exception):
        pass

    with pytest.raises(RigError, match=r"^servo\.limit_deg must be a number in \(0, 180\]"):
        require_range("servo", "limit_deg", 181, lo=0, hi=180, lo_open=True, error=RigError)


def test_require_positive_is_the_open_range_above_zero() -> None:
    require_positive("P", a=1, b=0.1)
    with pytest.raises(ValueError, match=r"^P\.b must be a positive finite number, got 0$"):
        require_positive("P", a=1, b=0)
