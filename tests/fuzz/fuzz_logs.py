"""Seeded fuzz of the experiment-log readers and the identification behind them.

    python tests/fuzz/fuzz_logs.py --mutations 300 --seed 16 \
        --json benchmarks/results/fuzz_logs.json

Input kinds: a plain ``t,u,y`` CSV and the CAN experiment log in python-can's BLF, ASC and
CSV formats (written by the runtime's ``ExperimentRecorder``), all of one synthetic relay
experiment on P(s) = e^{-s}/(5s+1).  Each case is one seeded mutation: for text logs a line
or a value changed (NaN, ±inf, 1e308, 1e300, 3.4e38, a long digit string, text, empty), a
time stamp scaled (1e8, 1e-300) or sent backwards, rows deleted, duplicated or swapped,
columns added or removed, non-UTF-8 bytes, truncation; for CAN logs a frame changed (data
bytes, DLC, id, time stamp), dropped, duplicated or reordered, written back with python-can,
or bytes of the file flipped or cut.

Each case runs in a forked child (a fresh copy of this process: no import cost, a hang or a
memory blow-up cannot take the harness with it) under a ``--timeout`` and an address-space
limit (``--memory`` MB): ``read_log`` then ``identify(models=fotd)`` as ``softplc replay``
does, and the result written with the product's JSON writer and read back strictly
(``NaN``/``Infinity`` refused).  Outcomes: **rejected** (LogError, or the errors replay
reports with exit 2), **accepted** (a result that is standard JSON), **traceback** (any
other exception), **bad_json** (a result that is not standard JSON), **hang**, **memory**.
Exit 1 when any traceback, bad_json, hang or memory case occurred.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import multiprocessing
import random
import resource
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]

import can  # noqa: E402

from identification.errors import LogError  # noqa: E402

KINDS = ("csv", "blf", "asc", "can_csv")
EXT = {"csv": ".csv", "blf": ".blf", "asc": ".asc", "can_csv": ".csv"}
ODD_VALUES = ["nan", "inf", "-inf", "1e308", "1e300", "3.4e38", "-3.4e38", "9" * 400, "abc",
              "", "0", "-0", "1e-300"]


# --- base logs ---------------------------------------------------------------------------
def _experiment() -> dict[str, Any]:
    from identification.synthetic import relay_experiment

    return relay_experiment([1.0], [5.0, 1.0], 1.0, 0.1, noise_sigma=0.01, seed=1)


def write_base(kind: str, path: Path) -> None:
    """The clean log of input kind ``kind`` at ``path``."""
    exp = _experiment()
    if kind == "csv":
        rows = zip(exp["t"], exp["u"], exp["y"], strict=True)
        lines = ["t,u,y"] + [f"{float(t)!r},{float(u)!r},{float(y)!r}" for t, u, y in rows]
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
        return
    from plc_runtime.io.can.recorder import ExperimentRecorder, ExperimentTap

    meta = {k: v for k, v in exp["meta"].items() if isinstance(v, (int, float, str, list))}
    rec = ExperimentRecorder(path).start()
    tap = ExperimentTap(rec, h=0.1, design="Rel2Ch2")
    n = len(exp["t"])
    for i in range(n):
        tap.update(i, exp["phase"][i], exp["y"][i], exp["u"][i], exp["y"][i])
    tap.finish(n - 1, meta)
    rec.stop()


# --- mutations ---------------------------------------------------------------------------
def _mutate_text(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    lines = data.split(b"\n")
    body = [i for i, ln in enumerate(lines) if ln.strip()][1:] or [0]
    op = rng.choice(["value", "value", "time_scale", "time_back", "delete", "delete_block",
                     "duplicate", "swap", "add_column", "drop_column", "non_utf8",
                     "truncate", "header"])
    i = rng.choice(body)
    sep = b"," if b"," in lines[i] else b" "
    cells = lines[i].split(sep)
    if op == "value":
        j = rng.randrange(len(cells))
        cells[j] = rng.choice(ODD_VALUES).encode()
        lines[i] = sep.join(cells)
    elif op == "time_scale":
        factor = rng.choice([1e8, 1e6, 1e-300, 1e300, -1.0])
        try:
            cells[0] = repr(float(cells[0]) * factor).encode()
        except ValueError:
            cells[0] = b"1e8"
        lines[i] = sep.join(cells)
    elif op == "time_back":
        k = rng.choice(body)
        lines[i], lines[k] = lines[k], lines[i]
    elif op == "delete":
        del lines[i]
    elif op == "delete_block":
        del lines[i:i + rng.choice([10, 100, 1000])]
    elif op == "duplicate":
        lines.insert(i, lines[i])
    elif op == "swap":
        lines[i] = sep.join(reversed(cells))
    elif op == "add_column":
        lines[i] = lines[i] + sep + b"1"
    elif op == "drop_column":
        lines[i] = sep.join(cells[:-1])
    elif op == "non_utf8":
        lines[i] = lines[i] + rng.choice([b"\xff", b"\xe9", b"\x80"])
    elif op == "truncate":
        return data[:rng.randrange(len(data))], f"truncated at {len(data)}"
    else:
        lines[0] = rng.choice([b"", b"x,y,z", b"t;u;y", b"t,u", lines[0] * 2])
    return b"\n".join(lines), f"{op} at line {i + 1}"


def _mutate_bytes(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    b = bytearray(data)
    op = rng.choice(["flip", "cut", "insert", "zero_block"])
    i = rng.randrange(len(b))
    if op == "flip":
        for _ in range(rng.choice([1, 4, 32])):
            b[rng.randrange(len(b))] = rng.randrange(256)
    elif op == "cut":
        del b[i:]
    elif op == "insert":
        b[i:i] = bytes(rng.randrange(256) for _ in range(rng.choice([1, 8, 100])))
    else:
        b[i:i + 256] = bytes(min(256, len(b) - i))
    return bytes(b), f"bytes {op} at {i}"


def _mutate_frames(path: Path, out: Path, rng: random.Random) -> str:
    """Frame-level damage, written back in the same format with python-can."""
    msgs = list(can.LogReader(str(path)))
    op = rng.choice(["data", "dlc", "id", "timestamp", "drop", "drop_block", "duplicate",
                     "reorder", "exp_u_huge"])
    i = rng.randrange(len(msgs))
    m = msgs[i]
    if op == "data":
        m.data = bytearray(rng.randrange(256) for _ in range(len(m.data)))
    elif op == "dlc":
        m.data = m.data[:rng.randrange(len(m.data) + 1)]
        m.dlc = len(m.data)
    elif op == "id":
        m.arbitration_id = rng.randrange(0x800)
    elif op == "timestamp":
        m.timestamp = rng.choice([1e8, -1.0, 0.0, 1e-300, m.timestamp + 1e4])
    elif op == "drop":
        del msgs[i]
    elif op == "drop_block":
        del msgs[i:i + rng.choice([10, 100, 300])]
    elif op == "duplicate":
        msgs.insert(i, msgs[i])
    elif op == "reorder":
        j = rng.randrange(len(msgs))
        msgs[i], msgs[j] = msgs[j], msgs[i]
    else:  # a finite but absurd value in a frame's payload (CRC left as it is)
        m.data = bytearray(m.data[:1]) + bytearray(b"\xff\x7f\x7f\xff") + m.data[5:]
    with can.Logger(str(out)) as logger:
        for msg in msgs:
            logger.on_message_received(msg)
    return f"frame {op} at {i}"


def make_case(kind: str, base: Path, out: Path, rng: random.Random) -> str:
    """Write one mutation of ``base`` to ``out``; returns its description."""
    data = base.read_bytes()
    if kind == "blf":
        if rng.random() < 0.5:
            return _mutate_frames(base, out, rng)
        data, what = _mutate_bytes(data, rng)
    elif kind in ("asc", "can_csv") and rng.random() < 0.5:
        return _mutate_frames(base, out, rng)
    else:
        data, what = _mutate_text(data, rng)
    out.write_bytes(data)
    return what


# --- one case in a forked child ----------------------------------------------------------
def _strict_json(text: str) -> Any:
    def refuse(name: str) -> Any:
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def _child(path: str, result_path: str, conn: Any, memory_mb: int) -> None:
    limit = memory_mb * 1024 * 1024
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    from identification.identify import identify, write_result
    from identification.readers import read_log

    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            exp = read_log(path)
            result = identify(exp, models=("fotd",), with_bode=False)
            write_result(result_path, result)
        _strict_json(Path(result_path).read_text(encoding="utf-8"))
        conn.send(("accepted", ""))
    except LogError as exc:
        conn.send(("rejected", str(exc)[:200]))
    except (ArithmeticError, np.linalg.LinAlgError) as exc:  # replay: exit 2, one line
        conn.send(("rejected", f"{type(exc).__name__}: {str(exc)[:200]}"))
    except MemoryError:
        conn.send(("memory", f"more than {memory_mb} MB"))
    except ValueError as exc:
        kind = "bad_json" if "non-standard JSON" in str(exc) else "rejected"
        conn.send((kind, f"{type(exc).__name__}: {str(exc)[:200]}"))
    except Exception as exc:  # the thing the campaign looks for
        conn.send(("traceback", f"{type(exc).__name__}: {str(exc)[:200]}"))


def check_case(path: Path, tmp: Path, timeout: float, memory_mb: int) -> tuple[str, str]:
    ctx = multiprocessing.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(str(path), str(tmp / "result.json"), child,
                                            memory_mb))
    proc.start()
    child.close()
    try:
        if parent.poll(timeout):
            outcome = parent.recv()
            proc.join(10.0)  # it only has to exit now
        else:
            outcome = ("hang", f"longer than {timeout} s")
    except EOFError:
        proc.join(10.0)
        outcome = ("traceback", f"the child died (exit {proc.exitcode})")
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join()
        parent.close()
    return outcome


def fuzz(kinds: list[str], n: int, seed: int, timeout: float = 30.0,
         memory_mb: int = 2048) -> dict[str, Any]:
    """Fuzz each input kind; the summary per kind."""
    summary: dict[str, Any] = {"seed": seed, "mutations_per_kind": n, "kinds": {}}
    with tempfile.TemporaryDirectory(prefix="fuzz_logs_") as d:
        tmp = Path(d)
        for kind in kinds:
            base = tmp / f"base{EXT[kind]}"
            write_base(kind, base)
            base_outcome = check_case(base, tmp, timeout, memory_mb)
            rng = random.Random(f"{seed}:{kind}")
            counts: Counter[str] = Counter()
            problems = []
            t0 = time.perf_counter()
            for i in range(n):
                case = tmp / f"case{i % 2}{EXT[kind]}"
                try:
                    what = make_case(kind, base, case, rng)
                except Exception as exc:  # noqa: BLE001 - python-can cannot write it
                    what = f"(mutation not writable: {type(exc).__name__})"
                    case.write_bytes(base.read_bytes()[: rng.randrange(1, 4096)])
                outcome, msg = check_case(case, tmp, timeout, memory_mb)
                counts[outcome] += 1
                if outcome not in ("rejected", "accepted"):
                    problems.append({"mutation": what, "outcome": outcome, "message": msg})
            summary["kinds"][kind] = {
                "base": base_outcome[0], "tried": n, "rejected": counts["rejected"],
                "accepted": counts["accepted"], "clean": counts["rejected"] + counts["accepted"],
                "tracebacks": counts["traceback"], "bad_json": counts["bad_json"],
                "hangs": counts["hang"], "memory": counts["memory"],
                "seconds": round(time.perf_counter() - t0, 1), "problems": problems}
    return summary


def _table(summary: dict[str, Any]) -> str:
    rows = ["| log format (clean log) | tried | clean | rejected (exit 2) | "
            "accepted (standard JSON) | tracebacks | non-standard JSON | hangs | memory | s |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for kind, c in summary["kinds"].items():
        rows.append(f"| {kind} ({c['base']}) | {c['tried']} | {c['clean']} | {c['rejected']} | "
                    f"{c['accepted']} | {c['tracebacks']} | {c['bad_json']} | {c['hangs']} | "
                    f"{c['memory']} | {c['seconds']} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mutations", type=int, default=300, help="per log format")
    ap.add_argument("--seed", type=int, default=16)
    ap.add_argument("--timeout", type=float, default=30.0, help="s per case (hang bound)")
    ap.add_argument("--memory", type=int, default=2048, help="MB address space per case")
    ap.add_argument("--kind", action="append", choices=KINDS, help="only this format")
    ap.add_argument("--json", help="write the summary here")
    ap.add_argument("--show", type=int, default=10)
    args = ap.parse_args(argv)
    summary = fuzz(args.kind or list(KINDS), args.mutations, args.seed, args.timeout,
                   args.memory)
    print(_table(summary))
    bad = 0
    for kind, c in summary["kinds"].items():
        bad += c["tracebacks"] + c["bad_json"] + c["hangs"] + c["memory"]
        for p in c["problems"][:args.show]:
            print(f"  {kind}: {p['outcome']}: {p['mutation']}: {p['message']}")
    if args.json:
        from identification.fileio import write_json

        write_json(args.json, summary)
    return 1 if bad or not all(math.isfinite(c["seconds"]) for c in summary["kinds"].values()) \
        else 0


if __name__ == "__main__":
    raise SystemExit(main())
