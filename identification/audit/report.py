"""The audit's outputs: the JSON document, the ranked table (CSV and HTML page with its
figure) and the per-loop trend figures with the detected episodes marked.

JSON (``audit.schema.json``, :data:`SCHEMA_VERSION`)::

    {"schema_version", "loops": [{"file", "verdict", "reason", "indices", "model",
     "suggested"}], "summary": {"loops", "verdicts": {verdict: n}, "to_act_on", ...}}

Ranking of the loops to act on: every verdict but ``ok`` and ``insufficient``, the most
urgent first: stiction, saturated, aggressive, disturbance, sluggish; within one verdict
by the PV error's standard deviation relative to the noise (the loops that lose most).
"""

from __future__ import annotations

import csv
import html
import json
import textwrap
from importlib import resources
from pathlib import Path
from typing import Any

SCHEMA_VERSION = 1
URGENCY = ("stiction", "saturated", "aggressive", "disturbance", "sluggish")
RANK_COLUMNS = ("rank", "file", "verdict", "reason", "action", "K", "Ti [s]",
                "suggested K", "suggested Ti [s]", "worst M_s")


def schema() -> dict[str, Any]:
    """The shipped JSON schema of the audit document."""
    return json.loads(resources.files(__package__).joinpath("audit.schema.json").read_text())


def document(loops: list[dict[str, Any]], thresholds: dict[str, Any]) -> dict[str, Any]:
    """The audit JSON from the loops' entries (``file`` first, episodes left out)."""
    out = [{k: v for k, v in loop.items() if k != "episodes"} for loop in loops]
    verdicts: dict[str, int] = {}
    for loop in out:
        verdicts[loop["verdict"]] = verdicts.get(loop["verdict"], 0) + 1
    ranked = ranking(out)
    return {"schema_version": SCHEMA_VERSION, "loops": out,
            "summary": {"loops": len(out), "verdicts": verdicts,
                        "to_act_on": [r["file"] for r in ranked],
                        "retune": sum(1 for r in ranked if r["suggested K"] is not None),
                        "thresholds": thresholds}}


def _loss(loop: dict[str, Any]) -> float:
    ind = loop.get("indices") or {}
    return -float(ind.get("excitation") or 0.0)


def ranking(loops: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The loops to act on, most urgent first, as rows of :data:`RANK_COLUMNS`."""
    act = [lp for lp in loops if lp["verdict"] in URGENCY]
    act.sort(key=lambda lp: (URGENCY.index(lp["verdict"]), _loss(lp)))
    rows = []
    for i, lp in enumerate(act, start=1):
        ctl = (lp.get("indices") or {}).get("controller") or {}
        sug = lp.get("suggested") or {}
        rows.append({"rank": i, "file": lp["file"], "verdict": lp["verdict"],
                     "reason": lp["reason"], "action": sug.get("action", ""),
                     "K": ctl.get("K"), "Ti [s]": ctl.get("Ti"),
                     "suggested K": sug.get("K"), "suggested Ti [s]": sug.get("Ti"),
                     "worst M_s": sug.get("Ms_worst")})
    return rows


def _fmt(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else ("" if v is None else str(v))


def write_table(path: Path, rows: list[dict[str, Any]]) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(RANK_COLUMNS)
        for r in rows:
            w.writerow([_fmt(r[c]) for c in RANK_COLUMNS])


def write_html(path: Path, doc: dict[str, Any], rows: list[dict[str, Any]],
               figure: str | None, trends: dict[str, str]) -> None:
    """A page with the verdict counts (figure) and the ranked table, linking the trends."""
    counts = ", ".join(f"{k}: {v}" for k, v in sorted(doc["summary"]["verdicts"].items()))
    head = "".join(f"<th>{html.escape(c)}</th>" for c in RANK_COLUMNS)
    body = []
    for r in rows:
        cells = []
        for c in RANK_COLUMNS:
            text = html.escape(_fmt(r[c]))
            if c == "file" and r["file"] in trends:
                text = f'<a href="{html.escape(trends[r["file"]])}">{text}</a>'
            cells.append(f"<td>{text}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    img = f'<p><img src="{html.escape(figure)}" alt="verdicts"></p>' if figure else ""
    page = ("<!doctype html><html><head><meta charset='utf-8'><title>Loop audit</title>"
            "<style>body{font-family:sans-serif}td,th{border:1px solid #ccc;padding:3px 6px}"
            "table{border-collapse:collapse}</style></head><body>"
            f"<h1>Loop audit: {doc['summary']['loops']} loops</h1><p>{html.escape(counts)}</p>"
            f"{img}<h2>Loops to act on, most urgent first</h2>"
            f"<table><tr>{head}</tr>{''.join(body)}</table></body></html>")
    path.write_text(page, encoding="utf-8")


def verdict_figure(path: Path, doc: dict[str, Any]) -> None:
    """Bar chart of the verdict counts."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    order = ["ok", *URGENCY, "insufficient"]
    counts = [doc["summary"]["verdicts"].get(v, 0) for v in order]
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.bar(order, counts, color=["tab:green"] + ["tab:red"] * len(URGENCY) + ["tab:gray"])
    ax.set_ylabel("loops")
    ax.set_title("Verdicts")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def trend_figure(path: Path, rec: Any, loop: dict[str, Any]) -> None:
    """SP, PV and CV over time (h), the detected episodes shaded, the verdict in the title."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    th = (rec.t - rec.t[0]) / 3600.0
    step = max(1, rec.t.size // 4000)  # plotted points: enough for a screen
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(9, 4.5))
    a1.plot(th[::step], rec.pv[::step], lw=0.7, label="PV")
    a1.plot(th[::step], rec.sp[::step], lw=1.0, label="SP")
    a2.plot(th[::step], rec.cv[::step], lw=0.7, color="tab:purple", label="CV")
    colours = {"oscillation": "tab:orange", "saturation": "tab:red"}
    for kind, spans in (loop.get("episodes") or {}).items():
        for i, (a, b) in enumerate(spans):
            for ax in (a1, a2):
                ax.axvspan(th[min(a, th.size - 1)], th[min(b, th.size) - 1], alpha=0.2,
                           color=colours.get(kind, "tab:gray"),
                           label=kind if (i == 0 and ax is a1) else None)
    units = (rec.meta.get("units") or {})
    a1.set_ylabel(f"PV, SP [{units.get('y', 'PV units')}]")
    a2.set_ylabel("CV [%]")
    a2.set_xlabel("time [h]")
    a1.legend(loc="upper right", fontsize=7)
    title = f"{Path(loop['file']).name}: {loop['verdict']} ({loop['reason']})"
    a1.set_title("\n".join(textwrap.wrap(title, 110, max_lines=2, placeholder=" …")),
                 fontsize=8)  # the whole reason where two lines hold it
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


__all__ = ["SCHEMA_VERSION", "URGENCY", "RANK_COLUMNS", "schema", "document", "ranking",
           "write_table", "write_html", "verdict_figure", "trend_figure"]
