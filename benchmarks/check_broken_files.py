"""`softplc check` on every kind of broken file: one line, exit 2, no traceback.

    python benchmarks/check_broken_files.py [--json benchmarks/results/check_broken_files.json]

Each case is a copy of the shipped configurations (as `softplc init` writes them) with one
thing broken: a referenced io-node file missing or with a typo inside, an EDS that is
binary, text, without 0x6401 or missing, a binary configuration, a plant that cannot be
simulated, an io-node bus that is mistyped.  Each is checked in a fresh interpreter
(`python -m plc_runtime check FILE`, from a directory that is not the configuration's); a
case passes when the exit code is 2, stderr is one line `softplc check: error: ...` and no
traceback appears.  The closed-stdout case (`check FILE | head -c 0`) passes with exit 0
and no traceback.  Target: every case passes.  Run against the installed package.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import softplc_configs

SHIPPED = Path(softplc_configs.__file__).resolve().parent


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text(encoding="utf-8")
    if old not in text:
        raise SystemExit(f"{path.name}: {old!r} not found (the shipped file changed)")
    path.write_text(text.replace(old, new, 1), encoding="utf-8")


def _eds(d: Path, content: bytes | str) -> str:
    target = d / "my.eds"
    if isinstance(content, bytes):
        target.write_bytes(content)
    else:
        target.write_text(content, encoding="utf-8")
    _edit(d / "double_tank_canopen.yaml", "      - node_id: 5\n",
          "      - node_id: 5\n        eds: my.eds\n")
    return "double_tank_canopen.yaml"


def _without(d: Path, index: str) -> str:
    text = (d / "cia401_io.eds").read_text(encoding="utf-8")
    return re.sub(rf"\[{index}(sub[0-9A-Fa-f]+)?\][^\[]*", "", text)


Case = Callable[[Path], str]
CASES: dict[str, Case] = {
    "system.io_node missing (can_io)": lambda d: (
        _edit(d / "double_tank_can.yaml", "io_node: io_node_double_tank.yaml",
              "io_node: missing.yaml"), "double_tank_can.yaml")[1],
    "system.io_node missing (canopen_io)": lambda d: (
        _edit(d / "double_tank_canopen.yaml", "io_node: io_node_double_tank_canopen.yaml",
              "io_node: missing.yaml"), "double_tank_canopen.yaml")[1],
    "typo inside the io-node file (can_io)": lambda d: (
        _edit(d / "io_node_double_tank.yaml", "command_timeout:", "comand_timeout:"),
        "double_tank_can.yaml")[1],
    "typo inside the io-node file (canopen_io)": lambda d: (
        _edit(d / "io_node_double_tank_canopen.yaml", "speedup:", "speedop:"),
        "double_tank_canopen.yaml")[1],
    "EDS binary garbage": lambda d: _eds(d, bytes(range(256)) * 4),
    "EDS text garbage": lambda d: _eds(d, "hello world\n"),
    "EDS without 0x6401": lambda d: _eds(d, _without(d, "6401")),
    "EDS file missing": lambda d: (
        _edit(d / "double_tank_canopen.yaml", "      - node_id: 5\n",
              "      - node_id: 5\n        eds: sub/cia401_io.eds\n"),
        "double_tank_canopen.yaml")[1],
    "binary configuration file": lambda d: (
        (d / "binary.yaml").write_bytes(bytes(range(256))), "binary.yaml")[1],
    "plant den: [10, -1.0e+308]": lambda d: (
        _edit(d / "runtime_demo.yaml", "den: [10.0, 1.0]", "den: [10, -1.0e+308]"),
        "runtime_demo.yaml")[1],
    "io-node bus interface: yes": lambda d: (
        _edit(d / "io_node_double_tank.yaml", "interface: remote", "interface: yes"),
        "io_node_double_tank.yaml")[1],
    "io-node bus interface: null": lambda d: (
        _edit(d / "io_node_double_tank.yaml", "interface: remote", "interface: null"),
        "io_node_double_tank.yaml")[1],
    "io-node bus channel: 1": lambda d: (
        _edit(d / "io_node_double_tank.yaml", 'channel: "ws://127.0.0.1:54701/"',
              "channel: 1"), "io_node_double_tank.yaml")[1],
    "io-node bus interface of 1 MB": lambda d: (
        _edit(d / "io_node_double_tank.yaml", "interface: remote",
              "interface: " + "x" * 1_000_000), "io_node_double_tank.yaml")[1],
}


def _site(root: Path) -> Path:
    d = root / "configs"
    d.mkdir()
    for f in SHIPPED.iterdir():
        if f.suffix in (".yaml", ".dbc", ".eds", ".st"):
            shutil.copyfile(f, d / f.name)
    return d


def run_case(name: str, make: Case, timeout: float) -> dict[str, object]:
    with tempfile.TemporaryDirectory(prefix="check_broken_") as tmp:
        d = _site(Path(tmp))
        path = d / make(d)
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "plc_runtime", "check", str(path)],
                              capture_output=True, text=True, errors="replace",
                              timeout=timeout, cwd=tmp)
        seconds = time.perf_counter() - t0
    lines = proc.stderr.strip().splitlines()
    ok = (proc.returncode == 2 and len(lines) == 1
          and lines[0].startswith("softplc check: error: ") and "Traceback" not in proc.stderr)
    return {"case": name, "exit": proc.returncode, "stderr_lines": len(lines), "ok": ok,
            "seconds": round(seconds, 2), "error": (lines[0] if lines else "")[:300]}


def run_closed_stdout(timeout: float) -> dict[str, object]:
    with tempfile.TemporaryDirectory(prefix="check_broken_") as tmp:
        d = _site(Path(tmp))
        cmd = (f"'{sys.executable}' -m plc_runtime check '{d / 'double_tank_can.yaml'}' "
               f"| head -c 0; exit ${{PIPESTATUS[0]}}")
        proc = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True,
                              errors="replace", timeout=timeout, cwd=tmp)
    ok = proc.returncode == 0 and "Traceback" not in proc.stderr
    return {"case": "check FILE | head -c 0 (closed stdout)", "exit": proc.returncode,
            "stderr_lines": len(proc.stderr.strip().splitlines()), "ok": ok, "seconds": None,
            "error": proc.stderr.strip()[:300]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--timeout", type=float, default=180.0, help="s per case")
    args = ap.parse_args(argv)
    rows = [run_case(name, make, args.timeout) for name, make in CASES.items()]
    rows.append(run_closed_stdout(args.timeout))
    print("| case | exit | stderr lines | one line, exit 2, no traceback |")
    print("|---|---:|---:|---|")
    for r in rows:
        print(f"| {r['case']} | {r['exit']} | {r['stderr_lines']} | "
              f"{'yes' if r['ok'] else 'NO: ' + str(r['error'])} |")
    passed = sum(bool(r["ok"]) for r in rows)
    print(f"\n{passed} of {len(rows)} cases pass (target: all)")
    if args.json:
        Path(args.json).write_text(json.dumps({"passed": passed, "cases": len(rows),
                                               "results": rows}, indent=1) + "\n")
    return 0 if passed == len(rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
