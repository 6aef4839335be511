"""The user guide's examples and the API modules' docstring examples run as tests."""

from __future__ import annotations

import doctest
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_user_guide_examples_run() -> None:
    result = doctest.testfile(str(ROOT / "docs" / "USER_GUIDE.md"), module_relative=False,
                              optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 10
    assert result.failed == 0


@pytest.mark.parametrize("module", ["identification.api", "plc_runtime.apps.api"])
def test_the_api_docstring_examples_run(module: str) -> None:
    import importlib

    result = doctest.testmod(importlib.import_module(module))
    assert result.attempted >= 3
    assert result.failed == 0


def test_from_identification_import_identify_is_the_function() -> None:
    import identification.identify  # noqa: F401 - the submodule, imported first on purpose
    from identification import Identification, identify

    assert callable(identify) and identify.__module__ == "identification.api"
    assert Identification.__module__ == "identification.api"
