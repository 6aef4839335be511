"""The log fuzz campaign (tests/fuzz/fuzz_logs.py, 300 per format in .ci/run) with a tiny
budget: the clean logs are accepted, damaged ones rejected or identified to standard
JSON, never a traceback, a hang or a memory blow-up."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

_PATH = Path(__file__).resolve().parent / "fuzz" / "fuzz_logs.py"
_spec = importlib.util.spec_from_file_location("fuzz_logs", _PATH)
fuzz_logs = importlib.util.module_from_spec(_spec)
sys.modules["fuzz_logs"] = fuzz_logs
_spec.loader.exec_module(fuzz_logs)


def test_fuzz_logs_short():
    summary = fuzz_logs.fuzz(["csv", "blf"], 6, seed=5, timeout=60.0)
    for kind, c in summary["kinds"].items():
        assert c["base"] == "accepted", kind
        assert c["tried"] == 6 and c["clean"] == 6, c["problems"]


def test_strict_json_refuses_nan():
    import pytest

    with pytest.raises(ValueError, match="non-standard JSON"):
        fuzz_logs._strict_json('{"K": NaN}')
    assert fuzz_logs._strict_json('{"K": null}') == {"K": None}
