"""BENCHMARKS.md is the current state: assembled from one section per benchmark, short,
each section saying how it was measured and when; the records beside it stay small."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _report_module():
    spec = importlib.util.spec_from_file_location("bench_report", ROOT / "benchmarks" / "report.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_benchmarks_md_is_the_assembly_of_the_sections():
    report = _report_module()
    text = (ROOT / "BENCHMARKS.md").read_text(encoding="utf-8")
    assert text == report.assemble(), "run python benchmarks/report.py"


def test_benchmarks_md_stays_a_summary():
    lines = (ROOT / "BENCHMARKS.md").read_text(encoding="utf-8").count("\n")
    assert lines <= 700, f"BENCHMARKS.md has {lines} lines (at most 700)"


def test_every_section_names_its_command_and_when_it_was_measured():
    for path in sorted((ROOT / "benchmarks" / "sections").glob("*.md")):
        text = path.read_text(encoding="utf-8")
        assert text.startswith("## "), f"{path.name}: starts with its '## ' title"
        for field in ("**Command:**", "**Measures:**", "**Target", "**Measured:**"):
            assert field in text, f"{path.name}: no {field} line"


def test_the_records_stay_small():
    results = ROOT / "benchmarks" / "results"
    total = sum(p.stat().st_size for p in results.rglob("*") if p.is_file())
    assert total <= 3 * 1024 * 1024, f"benchmarks/results holds {total / 2**20:.1f} MiB (at most 3)"
