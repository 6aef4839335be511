"""The configuration fuzz campaign as a test, with a short budget.

``tests/fuzz/fuzz_config.py`` (run by .ci/run with 300 mutations per configuration) is the
full campaign; here 40 seeded mutations per shipped configuration: no traceback, no hang,
every case rejected with one bounded error line (exit 2) or accepted and run cleanly, and
no mutation that must be refused is accepted.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parent / "fuzz" / "fuzz_config.py"
_spec = importlib.util.spec_from_file_location("fuzz_config", _PATH)
fuzz_config = importlib.util.module_from_spec(_spec)
sys.modules["fuzz_config"] = fuzz_config  # dataclasses look their module up there
_spec.loader.exec_module(fuzz_config)

@pytest.mark.parametrize("name", [
    "runtime_demo.yaml", "double_tank.yaml", "double_tank_relauto.yaml", "double_tank_can.yaml",
    "can_io.yaml",
    "deploy_socketcan_dbc.yaml", "io_node_double_tank.yaml",
])
def test_fuzz_shipped_configuration(name):
    summary = fuzz_config.fuzz([name], 40, seed=7, timeout=20.0)
    c = summary["configs"][name]
    assert c["tried"] == 40
    assert c["hangs"] == 0, c["problems"]
    assert c["tracebacks"] == 0, c["problems"]
    assert c["accepted_invalid"] == 0, c["problems"]
    assert c["bad_errors"] == 0, c["problems"]
    assert c["rejected"] + c["accepted"] == 40
    assert c["rejected"] > 20  # most mutations are invalid: the check really rejects


def test_mutations_are_seeded():
    a = fuzz_config.mutations("runtime_demo.yaml", 20, 3)
    b = fuzz_config.mutations("runtime_demo.yaml", 20, 3)
    assert [c.text for c in a] == [c.text for c in b]
    assert len({c.text for c in a}) > 15


def test_cli_prints_one_line_and_exits_2(tmp_path):
    case = fuzz_config.Case("non_utf8", True, b"tasks: []\n\xff\n", "non-UTF-8")
    outcome, msg = fuzz_config.check_cli(case, tmp_path, 60.0)
    assert outcome == "rejected", msg
    assert "not UTF-8" in msg
