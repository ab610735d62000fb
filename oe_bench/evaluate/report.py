"""The evaluation report: results.json (every sequence), results.md (the paper's table with 95% CIs), results.png."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Mapping, Sequence

from oe_bench.evaluate.rollout import HORIZON, SequenceResult, sequence_order
from oe_bench.evaluate.stats import summarize
from oe_data.shards.files import atomic, write_text
from oe_data.subsets import registry

REPORT_FORMAT = "oe-bench-eval/2"  # 2: "subsets"/"subset" where 1 said "types"/"type"
RESULTS_JSON = "results.json"
RESULTS_MD = "results.md"
RESULTS_PNG = "results.png"


def display(subset: str) -> str:
    """The name a report shows for a subset (Subset.display; the name itself for one not registered)."""
    return registry.get(subset).display if subset in registry.names() else subset


def build_report(results: Sequence[SequenceResult], subsets: Sequence[str], meta: Mapping) -> dict:
    """Everything the report files show; depends only on the results and meta, never on timing or scheduling."""
    order = sequence_order(subsets)
    ordered = sorted(results, key=lambda r: order(r.key))
    by_subset = {t: [r for r in ordered if r.subset == t] for t in subsets}
    summary = {t: summarize(t, rs).to_dict() for t, rs in by_subset.items() if rs}
    shown = [t for t in subsets if by_subset[t]]
    return {"format": REPORT_FORMAT, **dict(meta), "subsets": shown, "summary": summary,
            "average": cross_subset_average(summary, shown), "sequences": [r.to_dict() for r in ordered]}


def cross_subset_average(summary: Mapping, subsets: Sequence[str]) -> dict | None:
    """The paper's `avg` column: mean Avg. Len over the open-ended subsets (lang, the control, left out), where
    several subsets are evaluated; over every subset when fewer than two open-ended ones are."""
    if len(subsets) < 2:
        return None
    over = [t for t in subsets if t != "lang"]
    over = over if len(over) >= 2 else list(subsets)
    return {"subsets": over, "avg_len": sum(summary[t]["avg_len"] for t in over) / len(over)}


def _pct(x: float) -> str:
    return "–" if math.isnan(x) else f"{100 * x:.1f}"


def markdown(report: dict) -> str:
    cols = [f"LH-{i}" for i in range(1, HORIZON + 1)]
    lines = ["| Subset | " + " | ".join(cols) + " | Avg. Len |", "|---" * (len(cols) + 2) + "|"]
    for t in report["subsets"]:
        s = report["summary"][t]
        cells = [f"{_pct(v)}% ({_pct(lo)}–{_pct(hi)})" for v, (lo, hi) in zip(s["lh"], s["lh_ci"])]
        lo, hi = s["avg_len_ci"]
        lines.append(f"| {display(t)} | " + " | ".join(cells) + f" | {s['avg_len']:.2f} ({lo:.2f}–{hi:.2f}) |")
    counts = ", ".join(f"{display(t)} {report['summary'][t]['n']}" for t in report["subsets"])
    env = report.get("env", {})
    notes = [
        "",
        f"Sequences per subset: {counts}. LH-i: share of chains completing at least i subtasks in a row "
        f"(95% Wilson interval); Avg. Len: mean completed subtasks (95% bootstrap interval).",
        f"Policy: `{report.get('policy', '?')}`. Env: {env.get('env', '?')}, rendering: **{env.get('render', '?')}**. "
        f"Protocol: {report.get('protocol', {}).get('max_steps', '?')} steps per subtask, "
        f"execute steps per chunk: {report.get('protocol', {}).get('execute_steps') or 'whole chunk'}.",
    ]
    if env.get("warning"):
        notes.append(f"Note: {env['warning']}.")
    table = _task_table(report)
    return "\n".join(lines + notes + _average_table(report) + _fallback_notes(report)
                     + ["", "Per-task success (completed / attempted):", ""] + table) + "\n"


def _average_table(report: dict) -> list[str]:
    avg = report.get("average")
    if not avg:
        return []
    subsets = report["subsets"]
    head = "| | " + " | ".join(display(t) for t in subsets) + " | avg |"
    row = "| Avg. Len | " + " | ".join(f"{report['summary'][t]['avg_len']:.2f}" for t in subsets) + \
        f" | {avg['avg_len']:.2f} |"
    over = ", ".join(display(t) for t in avg["subsets"])
    return ["", f"Avg. Len per subset; avg: the mean over {over} (the paper's cross-subset average).", "", head,
            "|---" * (len(subsets) + 2) + "|", row]


def _fallback_notes(report: dict) -> list[str]:
    """Per subset: subtasks whose instruction the suite built as a fallback (oe-bench build --allow-fallback)."""
    lines = []
    for t in report["subsets"]:
        fb = report["summary"][t].get("fallbacks") or {}
        if not fb:
            continue
        chains = [r for r in report["sequences"] if r["subset"] == t]
        total, attempted = sum(len(r["tasks"]) for r in chains), sum(len(r["subtasks"]) for r in chains)
        kinds = "; ".join(f"{k}: {c['subtasks']} ({c['attempted']} attempted, {c['success']} solved)"
                          for k, c in fb.items())
        n = sum(c["subtasks"] for c in fb.values())
        m = sum(c["attempted"] for c in fb.values())
        lines.append(f"- {display(t)}: {n} of {total} subtasks are fallbacks, {m} of the {attempted} attempted "
                     f"({kinds})")
    if lines:
        lines = ["", "Fallbacks (instructions the suite built otherwise than its subset asks, see its manifest):"] + lines
    return lines


def _task_table(report: dict) -> list[str]:
    subsets = report["subsets"]
    tasks = sorted({task for t in subsets for task in report["summary"][t]["tasks"]})
    lines = ["| Task | " + " | ".join(display(t) for t in subsets) + " |", "|---" * (len(subsets) + 1) + "|"]
    for task in tasks:
        cells = []
        for t in subsets:
            c = report["summary"][t]["tasks"].get(task)
            cells.append(f"{c['success']}/{c['total']}" if c else "–")
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return lines


def bar_plot(report: dict, path: Path) -> None:
    """Grouped bars: LH-1..LH-5 per subset, Wilson intervals as error bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    subsets = report["subsets"]
    # Constrained layout keeps the legend below the axes inside the figure (tight_layout clipped it).
    fig, ax = plt.subplots(figsize=(8, 4.6), dpi=100, layout="constrained")
    width = 0.8 / max(1, len(subsets))
    x = np.arange(HORIZON)
    for k, t in enumerate(subsets):
        s = report["summary"][t]
        lh = 100 * np.array(s["lh"])
        ci = 100 * np.array(s["lh_ci"])
        err = np.clip(np.stack([lh - ci[:, 0], ci[:, 1] - lh]), 0, None)  # never negative, whatever the rounding
        ax.bar(x + (k - (len(subsets) - 1) / 2) * width, lh, width, yerr=err, capsize=2,
               label=f"{display(t)} (Avg. Len {s['avg_len']:.2f})")
    ax.set_xticks(x, [f"LH-{i}" for i in range(1, HORIZON + 1)])
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 105)
    ax.set_title(f"OE-CALVIN chain success (rendering: {report.get('env', {}).get('render', '?')})")
    fig.legend(fontsize=8, loc="outside lower center", ncol=min(len(subsets), 3), frameon=False)
    ax.grid(axis="y", alpha=0.3)
    try:
        with atomic(path) as tmp:
            fig.savefig(tmp, format="png", metadata={"Software": None})  # no version string: same report, same bytes
    finally:
        plt.close(fig)


def write_report(out: Path, report: dict) -> dict[str, Path]:
    """Write the three report files atomically; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / RESULTS_JSON, "markdown": out / RESULTS_MD, "plot": out / RESULTS_PNG}
    write_text(paths["json"], json.dumps(report, indent=1, sort_keys=False) + "\n")
    write_text(paths["markdown"], markdown(report))
    if report["subsets"]:
        bar_plot(report, paths["plot"])
    return paths
