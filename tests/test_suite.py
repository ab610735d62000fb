"""The suite format: records round-trip through Arrow, the reader checks what it opens, the info summary."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest

from oe_bench import suite
from oe_bench.suite import CALVIN_TASK_TOTALS, Subtask, SuiteError, SuiteSequence, open_suite, suite_info
from oe_data import images
from oe_data.errors import OEError
from oe_data.records import Segment

TASKS = ("open_drawer", "turn_on_led", "move_slider_left", "close_drawer", "turn_off_led")


def _red(h: int = 12, w: int = 20) -> bytes:
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[..., 0] = 200
    rgb[0, 0] = (1, 2, 3)
    return images.encode(rgb, "png")


def _sequence(i: int, type_: str) -> SuiteSequence:
    subs = []
    for k, task in enumerate(TASKS):
        instruction = (Segment(text="open the "), Segment(image=_red()), Segment(text=f" now {k}"))
        subs.append(Subtask(task, f"sentence of {task}", instruction, {"scene": "calvin_scene_D", "k": k}))
    state = {"led": i % 2, "lightbulb": 0, "slider": "right", "drawer": "closed", "red_block": "table",
             "blue_block": "slider_left", "pink_block": "table", "grasped": 0}
    return SuiteSequence(i, type_, state, np.arange(15.0) / 7, np.arange(24.0) / 3 + i, subs)


def write_small(path, types=("lang", "vos"), ids=(0, 3, 7), version=suite.FORMAT_VERSION):
    files = [{"type": t, **suite.write_sequences(path, t, [_sequence(i, t) for i in ids])} for t in types]
    counts = {t: {"sequences": len(ids), "tasks": dict(Counter(TASKS * len(ids)))} for t in types}
    manifest = {"kind": suite.KIND, "format_version": version, "level": "base", "seed": 0, "types": list(types),
                "files": files, "counts": counts, "source": {"path": "/x", "fingerprint": "ab" * 32},
                "fallbacks": [{"type": "vos", "sequence_id": 3, "position": 1, "task": "turn_on_led", "fallback": "lang"}]}
    suite.write_manifest(path, manifest)
    return path


def test_sequences_round_trip_with_inline_images(tmp_path):
    s = open_suite(write_small(tmp_path / "s"))
    assert s.subsets == ("lang", "vos") and s.level == "base"
    assert s.num_sequences() == 6 and s.num_sequences("vos") == 3 and s.sequence_ids("lang") == [0, 3, 7]
    rows = list(s.sequences("vos"))
    assert [r.sequence_id for r in rows] == [0, 3, 7] and all(r.subset == "vos" for r in rows)
    r = s.sequence(3, "vos")
    expected = _sequence(3, "vos")
    assert r.initial_state == expected.initial_state and list(r.initial_state) == list(expected.initial_state)
    np.testing.assert_array_equal(r.robot_obs, np.arange(15.0) / 7)
    np.testing.assert_array_equal(r.scene_obs, np.arange(24.0) / 3 + 3)
    assert r.tasks == TASKS
    sub = r.subtasks[1]
    assert sub.source_text == "sentence of turn_on_led" and sub.provenance == {"scene": "calvin_scene_D", "k": 1}
    assert sub.text == "open the <img> now 1"
    pixels = images.decode(sub.images[0])
    assert pixels.shape == (12, 20, 3) and tuple(pixels[5, 5]) == (200, 0, 0) and tuple(pixels[0, 0]) == (1, 2, 3)
    assert all(seg.frame is None for seg in sub.instruction)
    # Every type, in manifest order, when no type is given.
    assert [(q.subset, q.sequence_id) for q in s.sequences()][:4] == [("lang", 0), ("lang", 3), ("lang", 7), ("vos", 0)]


def test_writer_streams_batches_and_is_deterministic(tmp_path):
    a = suite.write_sequences(tmp_path / "a", "lang", (_sequence(i, "lang") for i in range(40)))
    b = suite.write_sequences(tmp_path / "b", "lang", [_sequence(i, "lang") for i in range(40)])
    assert a["rows"] == 40 and a["sha256"] == b["sha256"] and a["bytes"] == b["bytes"]
    assert not list((tmp_path / "a").rglob("*.tmp"))


def test_unknown_format_version_is_a_one_line_error(tmp_path):
    path = write_small(tmp_path / "s", version=99)
    with pytest.raises(SuiteError) as err:
        open_suite(path)
    line = err.value.line()
    assert isinstance(err.value, OEError) and "\n" not in line
    assert "format version 99" in line and f"version {suite.FORMAT_VERSION}" in line and "manifest.json" in line


def test_reader_refuses_what_is_not_a_complete_suite(tmp_path):
    with pytest.raises(SuiteError, match="manifest.json is missing"):
        open_suite(tmp_path)
    path = write_small(tmp_path / "s")
    (path / "manifest.json").write_text(json.dumps({"kind": "something-else", "format_version": 1}))
    with pytest.raises(SuiteError, match="not an OE-CALVIN suite"):
        open_suite(path)

    path = write_small(tmp_path / "t")
    table = path / suite.sequences_part("vos")
    data = table.read_bytes()
    table.write_bytes(data[: len(data) // 2])
    with pytest.raises(SuiteError, match="truncated"):
        open_suite(path)

    path = write_small(tmp_path / "u")
    table = path / suite.sequences_part("lang")
    data = bytearray(table.read_bytes())
    data[len(data) // 2] ^= 0xFF  # same size, different bytes
    table.write_bytes(bytes(data))
    with pytest.raises(SuiteError, match="checksum"):
        open_suite(path).verify()
    assert open_suite(write_small(tmp_path / "v")).verify() == 2

    with pytest.raises(SuiteError, match="no sequence 5"):
        open_suite(tmp_path / "v").sequence(5, "lang")
    with pytest.raises(SuiteError, match="no subset 'oif'"):
        list(open_suite(tmp_path / "v").sequences("oif"))


def test_info_counts_against_calvin_frequencies(tmp_path):
    d = suite_info(open_suite(write_small(tmp_path / "s")))
    assert d["sequences"] == {"lang": 3, "vos": 3} and d["subtasks"] == {"lang": 15, "vos": 15}
    assert d["tasks"]["open_drawer"] == {"lang": 3, "vos": 3} and d["tasks"]["stack_block"] == {"lang": 0, "vos": 0}
    assert len(d["tasks"]) == 34 and abs(sum(d["calvin_share"].values()) - 1.0) < 1e-9
    assert d["calvin_share"]["open_drawer"] == 379 / 5000
    assert d["fallbacks"] == {"vos": {"lang": 1}}


def test_calvin_task_totals_match_the_generated_sequences():
    from oe_bench.sequences import get_sequences

    counts = Counter(t for _, chain in get_sequences(1000) for t in chain)
    assert dict(counts) == CALVIN_TASK_TOTALS
