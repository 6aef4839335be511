"""Seeded fuzz of every shipped configuration: mutate, validate, build, run briefly.

    python tests/fuzz/fuzz_config.py --mutations 300 --seed 16 --cli 5 \
        --json benchmarks/results/fuzz_config.json
    python tests/fuzz/fuzz_config.py --mutations 40 --cli 5     # also through `softplc run`

Input kinds: the runtime configurations ``configs/runtime_demo.yaml``, ``double_tank.yaml``,
``double_tank_relauto.yaml``, ``double_tank_can.yaml``, ``can_io.yaml``,
``deploy_socketcan_dbc.yaml``, ``double_tank_canopen.yaml``, ``double_tank_hmi.yaml``; the
io-node configurations ``configs/io_node_double_tank.yaml`` and
``io_node_double_tank_canopen.yaml``.  Each case is one seeded mutation of the file
(tree level: a value's type or magnitude, a key renamed, added or deleted, a list entry
duplicated, a deep nesting; text level: bytes that are not UTF-8, a duplicated key line,
an alias bomb, a truncation, a flipped character).

Outcome of a case: **rejected** (a ConfigError: one line of at most 400 characters that
starts with the file's path - what `softplc run` prints with exit 2), **accepted** (built;
the runtime configurations without CAN then run 30 scans on the simulated clock, handoff
none, with no fault and no exception; those with a bus driver, ``can_io`` or
``canopen_io``, are built only: nothing is opened, no I/O-node process started),
**traceback** (any other exception, or an error line of the wrong shape), **bad_error**
(exit 2, but the line does not start with the file's path or is too long), **hang** (the
case took longer than ``--timeout`` s). A mutation that must never be accepted (a number
that became text or a list, a misspelt key, a non-finite number, a duplicate key,
non-UTF-8, a bomb) and was accepted is counted in ``accepted_invalid`` and listed. Exit
code 1 when any traceback, hang or accepted_invalid occurred (``--strict CONFIG``: only
problems in these configurations count).
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import io
import json
import random
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[2]

from plc_runtime.config.schema import MAX_ERROR_CHARS, ConfigError  # noqa: E402

KINDS = {
    "runtime_demo.yaml": "runtime",
    "double_tank.yaml": "runtime",
    "double_tank_relauto.yaml": "runtime",
    "double_tank_can.yaml": "runtime",
    "can_io.yaml": "runtime",
    "deploy_socketcan_dbc.yaml": "runtime",
    "io_node_double_tank.yaml": "io_node",
    "double_tank_canopen.yaml": "runtime",
    "double_tank_hmi.yaml": "runtime",
    "io_node_double_tank_canopen.yaml": "io_node",
}


BUS_DRIVERS = ("can_io", "canopen_io")
"""Drivers whose configurations are built, not run: running one would start a bus server
and an I/O node process per case."""


class CaseTimeout(Exception):
    pass


@dataclass
class Case:
    op: str
    must_reject: bool
    text: bytes
    detail: str


# --- mutations ---------------------------------------------------------------------------
def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, prefix + (i,))
    return out


def _get(doc: Any, path: tuple[Any, ...]) -> Any:
    for p in path:
        doc = doc[p]
    return doc


def _set(doc: Any, path: tuple[Any, ...], value: Any) -> None:
    _get(doc, path[:-1])[path[-1]] = value


def _typo(name: str, rng: random.Random) -> str:
    if len(name) < 2:
        return name + "x"
    i = rng.randrange(len(name))
    choice = rng.randrange(3)
    if choice == 0:
        return name[:i] + name[i + 1:] if len(name) > 2 else name + "_"
    if choice == 1:
        return name[:i] + name[i] + name[i:]
    return name + rng.choice(["_", "s", "x"])


def _scalar_paths(doc: Any) -> list[tuple[Any, ...]]:
    return [p for p in _paths(doc) if not isinstance(_get(doc, p), (dict, list))]


def _key_paths(doc: Any) -> list[tuple[Any, ...]]:
    return [p for p in _paths(doc) if isinstance(p[-1], str)]


def m_type(doc: Any, rng: random.Random) -> tuple[str, bool]:
    paths = [p for p in _scalar_paths(doc) if _get(doc, p) is not None]
    path = rng.choice(paths)
    old = _get(doc, path)
    new = rng.choice(["as_text", "as_list", "as_mapping", "null", "bool"])
    value = {"as_text": str(old).lower(), "as_list": [old], "as_mapping": {str(old): old},
             "null": None, "bool": not old if isinstance(old, bool) else True}[new]
    _set(doc, path, value)
    is_num = isinstance(old, (int, float)) and not isinstance(old, bool)
    must = (new in ("as_list", "as_mapping")
            or (new == "as_text" and (is_num or isinstance(old, bool)))
            or (new == "bool" and is_num))
    return f"{_fmt(path)}: {old!r} -> {new}", must


def m_number(doc: Any, rng: random.Random) -> tuple[str, bool]:
    paths = [p for p in _scalar_paths(doc)
             if isinstance(_get(doc, p), (int, float)) and not isinstance(_get(doc, p), bool)]
    if not paths:
        return m_type(doc, rng)
    path = rng.choice(paths)
    old = _get(doc, path)
    choices: list[tuple[Any, bool]] = [
        (0, False), (-old, False), (1e308, False), (-1e308, False), (float("inf"), True),
        (float("-inf"), True), (float("nan"), True), (10 ** 400, False), (1e-300, False),
        (old * 1000, False), (-1, False)]
    value, must = rng.choice(choices)
    _set(doc, path, value)
    return f"{_fmt(path)}: {old!r} -> {str(value)[:20]}", must


def m_rename(doc: Any, rng: random.Random) -> tuple[str, bool]:
    path = rng.choice(_key_paths(doc))
    parent = _get(doc, path[:-1])
    new = _typo(path[-1], rng)
    if new in parent:
        new += "_"
    parent[new] = parent.pop(path[-1])
    return f"{_fmt(path)} renamed {new!r}", True


def m_add(doc: Any, rng: random.Random) -> tuple[str, bool]:
    maps = [p for p in _paths(doc) if isinstance(_get(doc, p), dict)] + [()]
    path = rng.choice(maps)
    _get(doc, path)[rng.choice(["timout", "mesage", "extra", "gain", "Kp"])] = 1.0
    return f"{_fmt(path)}: an unknown key", True


def m_delete(doc: Any, rng: random.Random) -> tuple[str, bool]:
    path = rng.choice(_key_paths(doc))
    del _get(doc, path[:-1])[path[-1]]
    return f"{_fmt(path)} deleted", False


def m_duplicate_entry(doc: Any, rng: random.Random) -> tuple[str, bool]:
    lists = [p for p in _paths(doc) if isinstance(_get(doc, p), list) and _get(doc, p)]
    if not lists:
        return m_delete(doc, rng)
    path = rng.choice(lists)
    lst = _get(doc, path)
    lst.append(copy.deepcopy(rng.choice(lst)))
    return f"{_fmt(path)}: an entry duplicated", False


def m_long_string(doc: Any, rng: random.Random) -> tuple[str, bool]:
    paths = [p for p in _scalar_paths(doc) if isinstance(_get(doc, p), str)]
    if not paths:
        return m_type(doc, rng)
    path = rng.choice(paths)
    _set(doc, path, rng.choice(["", "x" * 100_000, "ü" * 300, "a/../../b", "\x00"]))
    return f"{_fmt(path)}: odd string", False


TREE_OPS = {"type": m_type, "number": m_number, "rename": m_rename, "add_key": m_add,
            "delete": m_delete, "duplicate_entry": m_duplicate_entry,
            "long_string": m_long_string}


def t_non_utf8(text: bytes, rng: random.Random) -> tuple[bytes, str, bool]:
    i = rng.randrange(len(text))
    bad = rng.choice([b"\xff", b"\xe9", b"\xc3\x28", b"\x80\x80", b"\xed\xa0\x80"])
    return text[:i] + bad + text[i:], f"bytes {bad!r} at {i}", True


def t_dup_line(text: bytes, rng: random.Random) -> tuple[bytes, str, bool]:
    lines = text.split(b"\n")
    keys = [i for i, ln in enumerate(lines)
            if ln.strip() and not ln.lstrip().startswith((b"-", b"#")) and b":" in ln]
    i = rng.choice(keys)
    lines.insert(i + 1, lines[i])
    return b"\n".join(lines), f"line {i + 1} duplicated", True


def t_bomb(text: bytes, rng: random.Random) -> tuple[bytes, str, bool]:
    bomb = [b'bomb0: &b0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for i in range(1, 9):
        bomb.append(f"bomb{i}: &b{i} [{', '.join([f'*b{i - 1}'] * 9)}]".encode())
    return b"\n".join(bomb) + b"\n" + text, "alias bomb", True


def t_deep(text: bytes, rng: random.Random) -> tuple[bytes, str, bool]:
    lines = text.split(b"\n")
    values = [i for i, ln in enumerate(lines) if re.match(rb"^\s*[\w-]+: \S", ln)]
    i = rng.choice(values)
    depth = rng.choice([70, 300, 1000])
    key = lines[i].split(b": ", 1)[0]
    lines[i] = key + b": " + b"[" * depth + b"1" + b"]" * depth
    return b"\n".join(lines), f"line {i + 1}: nested {depth} deep", True


def t_truncate(text: bytes, rng: random.Random) -> tuple[bytes, str, bool]:
    i = rng.randrange(len(text))
    return text[:i], f"truncated at {i}", False


def t_flip(text: bytes, rng: random.Random) -> tuple[bytes, str, bool]:
    i = rng.randrange(len(text))
    c = bytes([rng.choice(b"{}[]:,-&*!|>'\"#%@ 0a.\t")])
    return text[:i] + c + text[i + 1:], f"byte {i} -> {c!r}", False


TEXT_OPS = {"non_utf8": t_non_utf8, "deep": t_deep, "dup_key_line": t_dup_line,
            "alias_bomb": t_bomb,
            "truncate": t_truncate, "flip": t_flip}


def _fmt(path: tuple[Any, ...]) -> str:
    return "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in path).lstrip(".")


def _dump(doc: Any) -> bytes:
    return yaml.safe_dump(doc, default_flow_style=False, sort_keys=False,
                          allow_unicode=True).encode("utf-8")


def base_document(name: str) -> Any:
    return yaml.safe_load((ROOT / "configs" / name).read_text(encoding="utf-8"))


def mutations(name: str, n: int, seed: int) -> list[Case]:
    """``n`` seeded mutations of shipped configuration ``name``."""
    rng = random.Random(f"{seed}:{name}")
    base = base_document(name)
    base_text = _dump(base)
    cases = []
    ops = list(TREE_OPS) + list(TEXT_OPS)
    for _ in range(n):
        op = rng.choice(ops)
        if op in TREE_OPS:
            doc = copy.deepcopy(base)
            detail, must = TREE_OPS[op](doc, rng)
            cases.append(Case(op, must, _dump(doc), detail))
        else:
            text, detail, must = TEXT_OPS[op](base_text, rng)
            cases.append(Case(op, must, text, detail))
    return cases


# --- checking one case -------------------------------------------------------------------
def _check_runtime(path: Path, kind: str) -> None:
    """Load and build (ConfigError = rejected); then, for runtime configs, 30 sim scans."""
    from plc_runtime.config.registry import build_executor
    from plc_runtime.config.schema import load_config
    from plc_runtime.core.clock import SimClock
    from plc_runtime.core.handoff import make_handoff

    cfg = load_config(path)
    short_run = kind == "runtime" and not any(d.type in BUS_DRIVERS for d in cfg.io)
    ex = build_executor(cfg, clock=SimClock(), handoff=make_handoff("none"),
                        max_scans=30 if short_run else None)
    if short_run:
        report = ex.run()
        if report.faulted:
            raise RuntimeError(f"accepted, then a task faulted: {report.stop_reason}")


def _check_io_node(path: Path) -> None:
    from plc_runtime.config.schema import load_yaml
    from plc_runtime.io.can.node import IONode

    cfg = load_yaml(path)
    if not isinstance(cfg, dict):
        raise ConfigError(f"{path}: must be a YAML mapping")
    if cfg.get("protocol") == "canopen":   # as `softplc io-node` dispatches
        from plc_runtime.io.canopen.slave import CanopenSlave

        CanopenSlave(cfg, str(path), base=path.resolve().parent)
    else:
        IONode(cfg, where=str(path))


def _alarm(signum: int, frame: Any) -> None:
    raise CaseTimeout


def check_case(case: Case, kind: str, tmp: Path, timeout: float) -> tuple[str, str]:
    """Run one case; returns (outcome, message)."""
    path = tmp / "fuzz.yaml"
    path.write_bytes(case.text)
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, timeout)
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # the session's summary table
            if kind == "io_node":
                _check_io_node(path)
            else:
                _check_runtime(path, kind)
        return "accepted", ""
    except CaseTimeout:
        return "hang", f"longer than {timeout} s"
    except ConfigError as exc:
        msg = str(exc)
        ok = msg.startswith(f"{path}") and "\n" not in msg and len(msg) <= MAX_ERROR_CHARS
        return ("rejected" if ok else "bad_error"), msg[:300]
    except ValueError as exc:  # `softplc io-node` prints these with exit 2 (no traceback)
        if kind != "io_node":
            return "traceback", f"{type(exc).__name__}: {str(exc)[:200]}"
        return "bad_error", f"{type(exc).__name__}: {str(exc)[:200]}"
    except Exception as exc:  # the thing the campaign looks for
        return "traceback", f"{type(exc).__name__}: {str(exc)[:200]}"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def check_cli(case: Case, tmp: Path, timeout: float) -> tuple[str, str]:
    """The same case through ``softplc run`` (exit 2 and one line, or a run)."""
    path = tmp / "cli.yaml"
    path.write_bytes(case.text)
    timeout = max(timeout, 120.0)  # a fresh interpreter imports scipy: slow on a busy host
    try:
        p = subprocess.run([sys.executable, "-m", "plc_runtime", "run", str(path),
                            "--duration", "0.5"], capture_output=True, text=True,
                           timeout=timeout, cwd=tmp, errors="replace")
    except subprocess.TimeoutExpired:
        return "hang", f"softplc run longer than {timeout} s"
    lines = p.stderr.strip().splitlines()
    if "Traceback" in p.stderr or p.returncode not in (0, 1, 2, 3):
        return "traceback", f"exit {p.returncode}: {p.stderr[-300:]}"
    if p.returncode == 2:
        ok = len(lines) == 1 and len(lines[0]) <= MAX_ERROR_CHARS + 40
        return ("rejected" if ok else "traceback"), p.stderr[:300]
    return "accepted", f"exit {p.returncode}"


def fuzz(names: list[str], n: int, seed: int, timeout: float = 20.0,
         cli: int = 0) -> dict[str, Any]:
    """Fuzz each configuration in ``names``; the summary per input kind."""
    summary: dict[str, Any] = {"seed": seed, "mutations_per_config": n, "configs": {}}
    with tempfile.TemporaryDirectory(prefix="fuzz_config_") as d, \
            contextlib.chdir(ROOT):  # the shipped configurations name configs/softplc.dbc
        tmp = Path(d)
        for shipped in (ROOT / "configs").iterdir():   # the files a configuration names
            if shipped.suffix in (".dbc", ".eds", ".st") or shipped.name.startswith("io_node"):
                (tmp / shipped.name).write_bytes(shipped.read_bytes())
        for name in names:
            kind = KINDS[name]
            counts: Counter[str] = Counter()
            problems: list[dict[str, str]] = []
            t0 = time.perf_counter()
            cases = mutations(name, n, seed)
            for i, case in enumerate(cases):
                outcome, msg = check_case(case, kind, tmp, timeout)
                if outcome == "rejected" and i < cli and kind == "runtime":
                    outcome, msg = check_cli(case, tmp, timeout)
                counts[outcome] += 1
                if outcome == "accepted" and case.must_reject:
                    counts["accepted_invalid"] += 1
                    outcome = "accepted_invalid"
                if outcome in ("traceback", "hang", "accepted_invalid", "bad_error"):
                    problems.append({"op": case.op, "mutation": case.detail,
                                     "outcome": outcome, "message": msg})
            summary["configs"][name] = {
                "kind": kind, "tried": len(cases), "rejected": counts["rejected"],
                "accepted": counts["accepted"], "accepted_invalid": counts["accepted_invalid"],
                "tracebacks": counts["traceback"], "hangs": counts["hang"],
                "bad_errors": counts["bad_error"],
                "clean": counts["rejected"] + counts["accepted"] - counts["accepted_invalid"],
                "seconds": round(time.perf_counter() - t0, 1), "problems": problems}
    return summary


def _table(summary: dict[str, Any]) -> str:
    rows = ["| input | tried | clean | rejected (exit 2) | accepted | accepted invalid | "
            "error without file/key | tracebacks | hangs | s |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, c in summary["configs"].items():
        rows.append(f"| {name} | {c['tried']} | {c['clean']} | {c['rejected']} | "
                    f"{c['accepted']} | {c['accepted_invalid']} | {c['bad_errors']} | "
                    f"{c['tracebacks']} | "
                    f"{c['hangs']} | {c['seconds']} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mutations", type=int, default=300, help="per configuration")
    ap.add_argument("--seed", type=int, default=16)
    ap.add_argument("--timeout", type=float, default=20.0, help="s per case (hang bound)")
    ap.add_argument("--cli", type=int, default=0,
                    help="the first N rejected cases of each runtime config also through "
                         "`softplc run` (a subprocess each)")
    ap.add_argument("--config", action="append", choices=sorted(KINDS),
                    help="only this configuration (repeatable)")
    ap.add_argument("--strict", action="append", choices=sorted(KINDS),
                    help="exit 1 only for problems in these configurations (repeatable; "
                         "default: all)")
    ap.add_argument("--json", help="write the summary here")
    ap.add_argument("--show", type=int, default=10, help="problems to print per config")
    args = ap.parse_args(argv)
    summary = fuzz(args.config or list(KINDS), args.mutations, args.seed, args.timeout,
                   args.cli)
    print(_table(summary))
    bad = 0
    for name, c in summary["configs"].items():
        if args.strict is None or name in args.strict:
            bad += c["tracebacks"] + c["hangs"] + c["accepted_invalid"] + c["bad_errors"]
        for p in c["problems"][:args.show]:
            print(f"  {name}: {p['outcome']}: {p['op']} {p['mutation']}: {p['message']}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(summary, indent=1, allow_nan=False) + "\n")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
