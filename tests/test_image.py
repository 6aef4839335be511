"""The process image: typed variables, coercion, safe values."""

import pytest

from plc_runtime.core.image import ImageVar, ProcessImage


def make_image():
    return ProcessImage([
        ImageVar("y", "REAL", 0.5, "input"),
        ImageVar("u", "REAL", 0.0, "output", safe=0.0),
        ImageVar("fault", "BOOL", False, "input"),
        ImageVar("count", "INT", 0, "memory"),
        ImageVar("free", "REAL", 1.0, "output"),
    ])


def test_initial_values_types_and_coercion():
    img = make_image()
    assert img["y"] == 0.5 and img["fault"] is False
    img["count"] = 3.0
    img["u"] = 2
    assert img["count"] == 3 and isinstance(img["count"], int)
    assert img["u"] == 2.0 and isinstance(img["u"], float)
    assert img.names("output") == ["u", "free"]


def test_undeclared_names_and_bad_declarations_are_errors():
    img = make_image()
    with pytest.raises(KeyError, match="no variable 'nope'"):
        img["nope"] = 1.0
    with pytest.raises(KeyError, match="no variable 'nope'"):
        _ = img["nope"]
    with pytest.raises(ValueError, match="declared twice"):
        img.declare(ImageVar("y"))
    with pytest.raises(ValueError, match="unknown type 'FLOAT'"):
        ImageVar("z", "FLOAT")
    with pytest.raises(ValueError, match="direction"):
        ImageVar("z", "REAL", 0.0, "sideways")


def test_drive_safe_sets_only_outputs_with_a_safe_value():
    img = make_image()
    img["u"] = 7.0
    img["free"] = 3.0
    img["y"] = 9.0
    img.drive_safe()
    assert img["u"] == 0.0
    assert img["free"] == 3.0 and img["y"] == 9.0
