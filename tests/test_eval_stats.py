"""LH statistics against hand-computed values, confidence intervals, and the report files (table, plot, JSON)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from oe_bench.evaluate.report import build_report, markdown, write_report
from oe_bench.evaluate.rollout import SequenceResult, SubtaskResult
from oe_bench.evaluate.stats import (average_length, bootstrap_mean_interval, chain_rates, summarize, task_counts,
                                     wilson_interval)

TASKS = ("open_drawer", "turn_on_led", "move_slider_left", "lift_red_block_table", "push_blue_block_left")


def result(seq_id: int, completed: int, type_: str = "lang") -> SequenceResult:
    """A chain that completed `completed` subtasks, then failed on the next (unless it reached all five)."""
    subs = [SubtaskResult(TASKS[i], True, 50 + i, 10) for i in range(completed)]
    failure = None
    if completed < 5:
        subs.append(SubtaskResult(TASKS[completed], False, 360, 72))
        failure = {"subtask": completed, "task": TASKS[completed], "steps": 360}
    return SequenceResult(type_, seq_id, list(TASKS), completed, subs, failure)


def test_lh_rates_match_the_hand_computed_example():
    # Chains ending at 5, 3, 0, 1 successes: >=1: 3 of 4, >=2: 2, >=3: 2, >=4: 1, >=5: 1.
    lengths = [5, 3, 0, 1]
    assert chain_rates(lengths) == [0.75, 0.5, 0.5, 0.25, 0.25]
    assert average_length(lengths) == 2.25  # (5 + 3 + 0 + 1) / 4
    assert sum(chain_rates(lengths)) == pytest.approx(average_length(lengths))


def test_wilson_interval_by_hand():
    # 3/4: p = .75, z^2 = 3.8415; centre = (.75 + .4802) / 1.9604 = .6275;
    # half = 1.96 * sqrt(.046875 + .060025) / 1.9604 = .3269.
    lo, hi = wilson_interval(3, 4)
    assert lo == pytest.approx(0.30064, abs=1e-4) and hi == pytest.approx(0.95441, abs=1e-4)
    # At 0 successes the lower end is 0 and the upper z^2 / (n + z^2), not the normal interval's degenerate [0, 0].
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(3.8415 / 13.8415, abs=1e-4)
    lo, hi = wilson_interval(10, 10)
    assert hi == pytest.approx(1.0) and lo == pytest.approx(1 - 3.8415 / 13.8415, abs=1e-4)
    assert all(np.isnan(wilson_interval(0, 0)))


def test_bootstrap_interval_is_seeded_order_free_and_brackets_the_mean():
    lengths = [5, 3, 0, 1, 2, 2, 4, 0, 1, 3] * 5
    a = bootstrap_mean_interval(lengths)
    assert a == bootstrap_mean_interval(list(reversed(lengths)))  # independent of the order results arrive in
    assert a[0] < np.mean(lengths) < a[1]
    # The normal-approximation half width is 1.96 * sd / sqrt(n); the bootstrap's is close to it at n = 50.
    half = 1.96 * np.std(lengths) / np.sqrt(len(lengths))
    assert (a[1] - a[0]) / 2 == pytest.approx(half, rel=0.1)
    assert bootstrap_mean_interval([3]) == (3.0, 3.0)
    assert bootstrap_mean_interval(lengths, seed=1) != a


def test_task_counts_follow_calvin():
    # Completed subtasks count as successes, the failing one as one failure, later ones not at all.
    counts = task_counts([result(0, 5), result(1, 3), result(2, 0), result(3, 1)])
    assert counts["open_drawer"] == {"success": 3, "total": 4}
    assert counts["turn_on_led"] == {"success": 2, "total": 3}
    assert counts["move_slider_left"] == {"success": 2, "total": 2}
    assert counts["lift_red_block_table"] == {"success": 1, "total": 2}
    assert counts["push_blue_block_left"] == {"success": 1, "total": 1}


def example_report() -> dict:
    results = [result(i, c) for i, c in enumerate([5, 3, 0, 1])] + [result(i, 0, "vos") for i in range(4)]
    meta = {"source": {"fingerprint": "x"}, "policy": "replay", "env": {"env": "test", "render": "cpu",
                                                                          "warning": "renderers differ"},
            "protocol": {"max_steps": 360, "execute_steps": None, "horizon": 5}}
    return build_report(list(reversed(results)), ["lang", "vos"], meta)


def test_markdown_table_is_the_papers_layout():
    text = markdown(example_report())
    lines = text.splitlines()
    assert lines[0] == "| Subset | LH-1 | LH-2 | LH-3 | LH-4 | LH-5 | Avg. Len |"
    assert lines[2].startswith("| Lang | 75.0% (30.1–95.4) | 50.0% (15.0–85.0) | 50.0% (15.0–85.0) | "
                               "25.0% (4.6–69.9) | 25.0% (4.6–69.9) | 2.25 (")
    assert lines[3].startswith("| VOS | 0.0% (0.0–49.0) |")
    assert "rendering: **cpu**" in text and "renderers differ" in text
    assert "| open_drawer | 3/4 | 0/4 |" in text


def test_report_orders_sequences_and_summarises_each_subset():
    rep = example_report()
    assert [(s["subset"], s["sequence_id"]) for s in rep["sequences"]] == \
        [("lang", i) for i in range(4)] + [("vos", i) for i in range(4)]
    assert rep["summary"]["lang"]["lh"] == [0.75, 0.5, 0.5, 0.25, 0.25]
    assert rep["summary"]["vos"]["avg_len"] == 0.0
    assert rep["sequences"][2]["failure"] == {"subtask": 0, "task": "open_drawer", "steps": 360}
    assert summarize("lang", [result(0, 5)]).lh == [1.0] * 5


LEGEND_TOP = 425  # rows of the 460-pixel plot: the legend sits below the axes, in the figure's last rows


def _bar_heights(png, colour, rows=slice(0, LEGEND_TOP)) -> list[int]:
    """Pixel height of each run of columns drawn in `colour` (one run per bar), above the legend."""
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    img = img[rows]
    mask = (np.abs(img - np.array(colour)).sum(axis=2) < 30)
    cols = mask.sum(axis=0)
    runs, current = [], []
    for x, n in enumerate(cols):
        if n > 0:
            current.append(n)
        elif current:
            runs.append(max(current))
            current = []
    return runs


def test_bar_plot_heights_follow_the_rates(tmp_path):
    rep = example_report()
    paths = write_report(tmp_path, rep)
    # Matplotlib's first colour (tab:blue) is lang: five bars, left to right, in the ratio .75 : .5 : .5 : .25 : .25.
    bars = _bar_heights(paths["plot"], (31, 119, 180))
    assert len(bars) == 5
    assert bars[0] / bars[1] == pytest.approx(1.5, rel=0.03)
    assert bars[1] == pytest.approx(bars[2], abs=1) and bars[3] == pytest.approx(bars[4], abs=1)
    assert bars[0] / bars[4] == pytest.approx(3.0, rel=0.03)
    # vos (tab:orange) is at 0% everywhere: no orange bar at all above the legend.
    assert _bar_heights(paths["plot"], (255, 127, 14)) == []


def test_the_legend_is_inside_the_figure(tmp_path):
    """Five subsets: every subset's legend patch is drawn whole in the figure's last rows (it used to be clipped)."""
    rep = example_report()
    rep["subsets"] = ["lang", "vos", "oif", "vgr", "vdl"]
    rep["summary"].update({t: rep["summary"]["lang"] for t in ("oif", "vgr", "vdl")})
    png = write_report(tmp_path, rep)["plot"]
    assert np.asarray(Image.open(png)).shape[:2] == (460, 800)
    tab = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189)]
    for colour in tab:
        patches = _bar_heights(png, colour, slice(LEGEND_TOP, None))
        assert len(patches) == 1 and 5 <= patches[0] <= 12, (colour, patches)


def test_report_files_are_byte_identical_for_the_same_results(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    write_report(a, example_report())
    write_report(b, example_report())
    for name in ("results.json", "results.md", "results.png"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    data = json.loads((a / "results.json").read_text())
    assert data["format"] == "oe-bench-eval/2" and len(data["sequences"]) == 8


def test_estimate_reproduces_the_recipes_wall_times():
    from oe_bench.evaluate.estimate import Estimate, duration

    # EVAL_RECIPE §2: 82.1 ms per step, 77.4 ms per reset, 1500 sequences on one core: ~17.6 h realistic,
    # ~61.8 h worst.
    est = Estimate(1500, 1, 0.0821, 0.0, 5, 0.0774)
    assert est.realistic_s / 3600 == pytest.approx(17.6, rel=0.02)
    assert est.worst_s / 3600 == pytest.approx(61.8, rel=0.01)
    # 32 workers: linear; a 50 ms policy call every 5 steps adds 10 ms per step.
    assert Estimate(1500, 32, 0.0821, 0.0, 5, 0.0774).worst_s == pytest.approx(est.worst_s / 32)
    slower = Estimate(1500, 1, 0.0821, 0.05, 5, 0.0774)
    assert slower.worst_s - est.worst_s == pytest.approx(1500 * 1800 * 0.01)
    assert duration(45) == "45 s" and duration(600) == "10 min" and duration(61.8 * 3600) == "61.8 h"


def test_wilson_bounds_are_exactly_0_and_1_at_the_ends():
    # Float rounding used to leave e.g. 5.6e-17 for the lower bound at 0 successes: the plot's error bar went negative.
    for n in list(range(1, 400)) + [1000]:
        lo0, hi0 = wilson_interval(0, n)
        lo1, hi1 = wilson_interval(n, n)
        assert lo0 == 0.0 and hi1 == 1.0 and 0 < hi0 < 1 and 0 < lo1 < 1, n


def test_a_report_with_0_and_100_percent_rows_at_300_sequences_is_complete(tmp_path):
    results = [result(i, 5) for i in range(300)] + [result(i, 0, "vos") for i in range(300)]
    rep = build_report(results, ["lang", "vos"], {"env": {"render": "cpu"}})
    paths = write_report(tmp_path, rep)
    assert rep["summary"]["lang"]["lh_ci"][4][1] == 1.0 and rep["summary"]["vos"]["lh_ci"][0][0] == 0.0
    assert paths["plot"].is_file() and Image.open(paths["plot"]).size == (800, 460)
    assert len(_bar_heights(paths["plot"], (31, 119, 180))) == 5  # five lang bars at 100 %
    assert "| Lang | 100.0% (98.7–100.0) |" in (tmp_path / "results.md").read_text()


def test_the_papers_cross_subset_average_leaves_lang_out():
    results = [result(i, c, t) for t, cs in (("lang", [5, 5]), ("vos", [3, 1]), ("oif", [2, 0]), ("vgr", [1, 1]))
               for i, c in enumerate(cs)]
    rep = build_report(results, ["lang", "vos", "oif", "vgr"], {})
    assert rep["average"] == {"subsets": ["vos", "oif", "vgr"], "avg_len": pytest.approx((2 + 1 + 1) / 3)}
    text = markdown(rep)
    assert "| Avg. Len | 5.00 | 2.00 | 1.00 | 1.00 | 1.33 |" in text and "mean over VOS, OIF, VGR" in text
    two = build_report(results[:4], ["lang", "vos"], {})
    assert two["average"] == {"subsets": ["lang", "vos"], "avg_len": 3.5}  # fewer than two open-ended subsets: all
    assert build_report(results[:2], ["lang"], {})["average"] is None and "| avg |" not in markdown(
        build_report(results[:2], ["lang"], {}))


def test_fallbacks_are_counted_per_type():
    a, b = result(0, 1, "vgr"), result(1, 5, "vgr")
    a.fallbacks = [None, "lang", "lang", None, None]  # subtask 1 attempted and failed, subtask 2 never reached
    b.fallbacks = [None, "lang", None, None, "other-scene"]
    rep = build_report([a, b, result(0, 2, "vos")], ["vgr", "vos"], {})
    assert rep["summary"]["vgr"]["fallbacks"] == {"lang": {"subtasks": 3, "attempted": 2, "success": 1},
                                                  "other-scene": {"subtasks": 1, "attempted": 1, "success": 1}}
    assert rep["summary"]["vos"]["fallbacks"] == {}
    text = markdown(rep)
    assert ("- VGR: 4 of 10 subtasks are fallbacks, 3 of the 7 attempted (lang: 3 (2 attempted, 1 solved); "
            "other-scene: 1 (1 attempted, 1 solved))") in text and "- VOS" not in text
    back = SequenceResult.from_dict(json.loads(json.dumps(a.to_dict())))
    assert back.fallbacks == a.fallbacks and SequenceResult.from_dict(result(0, 1).to_dict()).fallbacks == []
