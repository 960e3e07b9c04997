"""The rig file's schema: defaults, the deg spelling, a stable hash, to_dict round trips, and
one-line errors naming the key, the value and what is allowed."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ballplate.rigs import BUILTIN_RIGS, RigError, check_rig, load_rig, parse_rig, rig_from_dict

MINIMAL = """
schema = 1
[plate]
shape = "round"
size_m = 0.1
[ball]
radius_m = 0.02
mass_kg = 0.0027
[mechanism]
kind = "two-servo-direct"
[servos]
speed_rad_per_s = 5.0
range_deg = [-60, 60]
[control]
rate_hz = 50
tilt_limit_deg = 15
[sensor]
kind = "camera"
rate_hz = 60
latency_s = 0.03
resolution_px = [640, 480]
"""


def test_minimal_rig_fills_defaults_and_converts_degrees() -> None:
    rig = parse_rig(MINIMAL, default_name="mine")
    assert rig.name == "mine"
    assert rig.control.tilt_limit_rad == math.radians(15)
    assert rig.plate.ball_lost_beyond_m == 0.1
    assert rig.ball.hollow is True
    assert rig.sensor.mount == "above"
    assert rig.servo_count == 2
    check_rig(rig)


@pytest.mark.parametrize("name", BUILTIN_RIGS)
def test_to_dict_round_trips_and_the_hash_is_stable(name: str) -> None:
    rig = load_rig(name)
    again = rig_from_dict(rig.to_dict())
    assert again == rig
    assert again.content_hash() == rig.content_hash()
    assert len(rig.content_hash()) == 16


def test_hash_ignores_name_and_description_but_not_numbers() -> None:
    a = parse_rig(MINIMAL)
    b = parse_rig('name = "other"\ndescription = "x"\n' + MINIMAL)
    c = parse_rig(MINIMAL.replace("rate_hz = 50", "rate_hz = 51"))
    assert a.content_hash() == b.content_hash() != c.content_hash()
    assert len({load_rig(n).content_hash() for n in BUILTIN_RIGS}) == len(BUILTIN_RIGS)


def test_the_rig_hash_is_pinned() -> None:
    """Changing a number of the `rig` rig changes its hash (and every policy's metadata)."""
    assert load_rig("rig").content_hash() == "71f43df859aeed75"


BAD = [
    (MINIMAL.replace("schema = 1", "schema = 2"), "schema = 2: this ballplate reads rig files "
     "of schema 1"),
    (MINIMAL.replace('shape = "round"', 'shape = "oval"'),
     "plate.shape = 'oval' is not one of 'square', 'round'"),
    (MINIMAL.replace("size_m = 0.1", "size_m = -0.1"),
     r"plate.size_m = -0.1 is out of range: must be in \(0, 5\] m"),
    (MINIMAL.replace("size_m = 0.1", 'size_m = "0.1"'),
     "plate.size_m = '0.1' is a string, not a number"),
    (MINIMAL.replace("mass_kg = 0.0027", "mass_kg = 0.0027\ncolour = 'orange'"),
     "ball.colour is not a known key; known: hollow, mass_kg, radius_m"),
    (MINIMAL.replace("tilt_limit_deg = 15", "tilt_limit_deg = 75"),
     r"control.tilt_limit_rad = 1.309 is out of range: must be in \(0, 1.0472\) rad"),
    (MINIMAL.replace("tilt_limit_deg = 15", "tilt_limit_deg = 15\ntilt_limit_rad = 0.2"),
     "given twice"),
    (MINIMAL.replace('kind = "two-servo-direct"', 'kind = "four-servo"'),
     "mechanism.kind = 'four-servo' is not one of"),
    (MINIMAL.replace('kind = "camera"', 'kind = "sonar"'), "sensor.kind = 'sonar' is not one"),
    (MINIMAL.replace("range_deg = [-60, 60]", "range_deg = [60, -60]"), "min < max"),
    (MINIMAL.replace("resolution_px = [640, 480]", "resolution_px = [640.5, 480]"),
     r"sensor.resolution_px = \[640.5, 480\] must be \[width, height\]"),
    (MINIMAL.replace("[ball]", "[ball]\nhollow = 1"), "ball.hollow = 1 must be true or false"),
    (MINIMAL.replace("radius_m = 0.02", "radius_m = 0.2"),
     "ball.radius_m = 0.2 must be smaller than plate.size_m = 0.1"),
    (MINIMAL.replace("[control]", "[randomization]\ncamera_hz = [60, 30]\n[control]"),
     "randomization.camera_hz = .60, 30. has min > max"),
    (MINIMAL.replace("[control]", "[randomization]\nwind = [0, 1]\n[control]"),
     "randomization.wind is not a known key"),
    (MINIMAL.replace("[sensor]", "[sensor]\nposition_m = [0, 0, 0.5]\nmount = 'below'"),
     "puts the camera above the plate but sensor.mount = 'below'"),
    (MINIMAL.replace("[ball]\n", "").replace("radius_m = 0.02\nmass_kg = 0.0027\n", ""),
     r"the rig lacks its \[ball\] section"),
    (MINIMAL.replace("speed_rad_per_s = 5.0\n", ""), "servos lacks speed_rad_per_s"),
    ("schema = 1\nplate = [", "not valid TOML"),
    (MINIMAL + "\n[[plate.markers]]\nid = 0\ncenter_m = [0.09, 0.09]\nsize_m = 0.03\n", None),
]


@pytest.mark.parametrize(("text", "message"), [b for b in BAD if b[1] is not None])
def test_bad_rigs_get_one_line_naming_the_key(text: str, message: str) -> None:
    with pytest.raises(RigError, match=message) as caught:
        parse_rig(text)
    assert "\n" not in str(caught.value)


def test_a_square_marker_layout_on_a_round_plate_is_refused() -> None:
    rig = parse_rig(BAD[-1][0])
    with pytest.raises(RigError, match="plate.markers id 0 .* does not lie on the round plate"
                       ".*square layout on a round plate"):
        check_rig(rig)


def test_files_errors_name_the_path(tmp_path: Path) -> None:
    with pytest.raises(RigError, match="no such rig file"):
        load_rig(tmp_path / "missing.toml")
    with pytest.raises(RigError, match="is a folder"):
        load_rig(str(tmp_path) + "/")
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe")
    with pytest.raises(RigError, match="bad.toml: cannot read"):
        load_rig(bad)
    bad.write_text("schema = 1\n[plate]\nshape = 3\n")
    with pytest.raises(RigError, match=r"bad.toml: the rig lacks its \[ball\] section"):
        load_rig(bad)
    with pytest.raises(RigError, match="neither a built-in rig"):
        load_rig("nosuchrig")


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=300))
def test_random_text_never_crashes_the_parser(text: str) -> None:
    try:
        parse_rig(text)
    except RigError as exc:
        assert "\n" not in str(exc)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, len(MINIMAL) - 1), st.characters())
def test_corrupted_rig_is_a_rig_or_a_rig_error(pos: int, char: str) -> None:
    text = MINIMAL[:pos] + char + MINIMAL[pos + 1:]
    try:
        rig = parse_rig(text)
    except RigError as exc:
        assert "\n" not in str(exc)
    else:
        assert rig_from_dict(rig.to_dict()) == rig
