"""Cyclomatic complexity of the four packages, the radon measure of the architecture issue.

    python benchmarks/complexity.py [--json OUT]

Prints the number of blocks (functions, methods, classes) graded C or worse (CC > 10),
that number per 1,000 lines (all lines of the packages' .py files, as ``wc -l`` counts
them), and every block above complexity 20.  Targets: no block above 20; C-or-worse
<= 2 per 1,000 lines.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from radon.complexity import cc_visit

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("plc_runtime", "function_blocks", "identification", "plant_sim")


def measure() -> dict[str, object]:
    lines = 0
    c_or_worse: list[tuple[str, str, int]] = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            text = path.read_text(encoding="utf-8")
            lines += text.count("\n")
            rel = str(path.relative_to(ROOT))
            for block in cc_visit(text):
                blocks = [block, *getattr(block, "methods", [])]
                for b in blocks:
                    if b.complexity > 10:
                        name = getattr(b, "fullname", b.name)
                        c_or_worse.append((rel, name, b.complexity))
    c_or_worse = sorted(set(c_or_worse), key=lambda r: -r[2])
    return {"lines": lines, "c_or_worse": len(c_or_worse),
            "per_1000_lines": round(1000.0 * len(c_or_worse) / lines, 2),
            "above_20": [{"file": f, "block": n, "cc": c} for f, n, c in c_or_worse if c > 20]}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", help="write the figures as JSON")
    args = p.parse_args()
    m = measure()
    print(f"lines {m['lines']}, blocks C or worse (CC > 10): {m['c_or_worse']} "
          f"= {m['per_1000_lines']} per 1,000 lines (target <= 2)")
    above = m["above_20"]
    assert isinstance(above, list)
    print(f"blocks above CC 20: {len(above)} (target 0)")
    for r in above:
        print(f"  {r['cc']:3d}  {r['file']}  {r['block']}")
    if args.json:
        Path(args.json).write_text(json.dumps(m, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
