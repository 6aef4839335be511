"""Assemble ``BENCHMARKS.md`` from one section file per benchmark.

    python benchmarks/report.py           # write BENCHMARKS.md
    python benchmarks/report.py --check   # exit 1 if BENCHMARKS.md is not the assembly

Each benchmark keeps its current state in ``benchmarks/sections/<name>.md``: the command,
what it measures, the target, today's figure and the commit it was measured at (the
section's ``Measured:`` line). Its current record, where it writes one, is
``benchmarks/results/<name>.json``. Re-running a benchmark means updating its section; this
script then rebuilds the report, so the report never holds a figure no section owns.
Sections appear in ``ORDER``; a section not listed there follows, alphabetically.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SECTIONS = ROOT / "benchmarks" / "sections"
REPORT = ROOT / "BENCHMARKS.md"

ORDER = [
    "scan_jitter", "fb_speed", "plant_step", "loop_bank",
    "identification_speed", "cli_startup", "replay_speed", "identification_accuracy",
    "identification_peers", "identification_calibration", "batch", "tuning_certainty",
    "experiment_time", "relauto_scan", "demo", "replay_many",
    "canopen_throughput", "canopen_fault", "canopen_failsafe", "st_equivalence", "st_watchdog",
    "retain_kill", "hmi_latency", "hmi_refusals", "log_import", "record_check",
    "check_broken_files", "audit_accuracy", "audit_speed", "fuzz", "complexity",
]

HEADER = """# Benchmarks

The product's measured figures, one section per benchmark: the command, what it measures,
the target, today's figure and the commit it was measured at. Machine: the project's
shared 2-core VM (24 GiB, CPython 3.11, numpy 2.4, scipy 1.17). The machine is shared and
noisy: figures are medians of repeats or of whole runs, ratios come from one run, and
single stalls of the VM dominate every maximum.

This file is generated: `python benchmarks/report.py` assembles it from
`benchmarks/sections/*.md`; current records are in `benchmarks/results/`. Limits that a
measurement established once (what no method of the kind can reach on these records) are
notes in `docs/design/`.
"""


def section_names() -> list[str]:
    """The section files' names in report order."""
    present = sorted(p.stem for p in SECTIONS.glob("*.md"))
    known = [name for name in ORDER if name in present]
    return known + [name for name in present if name not in ORDER]


def assemble() -> str:
    """The report's text: the header, then every section as written."""
    bodies = [(SECTIONS / f"{name}.md").read_text(encoding="utf-8").strip()
              for name in section_names()]
    return "\n".join([HEADER] + [body + "\n" for body in bodies])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="exit 1 if BENCHMARKS.md differs from the assembled sections")
    args = parser.parse_args(argv)
    text = assemble()
    if args.check:
        current = REPORT.read_text(encoding="utf-8") if REPORT.exists() else ""
        if current != text:
            print("BENCHMARKS.md is not current: run python benchmarks/report.py",
                  file=sys.stderr)
            return 1
        return 0
    REPORT.write_text(text, encoding="utf-8")
    print(f"wrote {REPORT.relative_to(ROOT)} ({text.count(chr(10))} lines, "
          f"{len(section_names())} sections)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
