"""The subset registry's contract, on the committed fixture: every registered subset builds a valid sample and
(where it has one) a suite row; a subset added at run time goes through a whole conversion."""

from __future__ import annotations


import numpy as np
import pyarrow as pa
import pytest

from fixtures import CALVIN_TINY as FIXTURE
from oe_bench import kit as kit_module
from oe_bench import sim_render
from oe_bench.build_config import BuildConfig, subtask_rng
from oe_bench.rows import build_sequence, row_builder
from oe_bench.sequences import eval_sequences
from oe_bench.suite import SUBSETS as SUITE_SUBSETS
from oe_data import images, layout
from oe_data.config import SUBSETS as config_SUBSETS
from oe_data.config import ConvertConfig
from oe_data.convert import convert
from oe_data.plan import make_plan, sample_rng
from oe_data.records import Sample, Segment
from oe_data.resources import load_resources
from oe_data.sources.calvin import open_calvin
from oe_data.subsets import BuildContext, PlanItem, Subset, get, names, register, registry, unregister
from oe_data.subsets.base import SEGMENTS, WINDOWS



@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    """The fixture's validation split converted with every subset (its resources are what builders load)."""
    out = tmp_path_factory.mktemp("subsets") / "val"
    config = ConvertConfig(fractions={s: 1.0 for s in config_SUBSETS}, segment_length=16)
    convert(FIXTURE / "validation", out, config)
    return out, config, open_calvin(FIXTURE / "validation")["validation"]


def check_segments(sample: Sample) -> None:
    """The Segment rules: one kind per segment, no empty or doubled text, frames inside the sample, images decode."""
    kinds = ["text" if s.text is not None else "image" if s.image is not None else "frame" for s in sample.instruction]
    assert sample.instruction and all(s.text for s in sample.instruction if s.text is not None)
    assert not any(a == b == "text" for a, b in zip(kinds, kinds[1:])), kinds
    assert all(sample.start_frame <= f <= sample.end_frame for f in sample.frames())
    for s in sample.instruction:
        if s.image is not None:
            assert images.decode(s.image).ndim == 3


def text_of(segments) -> str:
    return "".join(s.text if s.text is not None else "<img>" for s in segments)


@pytest.mark.parametrize("name", names())
def test_every_subset_builds_a_valid_sample_on_the_fixture(name, converted):
    out, config, split = converted
    spec = get(name)
    assert spec.name == name and spec.display and spec.made_from in (WINDOWS, SEGMENTS)
    items = [i for i in make_plan(split, config).items if i.subset == name]
    assert items, f"the plan drew no {name} item from the fixture"
    ctx = BuildContext(config, load_resources(out, config))
    built = [spec.build(item, sample_rng(config.seed, item), ctx) for item in items]
    samples = [s for s in built if s is not None]
    assert samples, f"{name} built no sample from {len(items)} items"
    for item, sample in zip(items, built):
        if sample is None:
            continue
        assert (sample.sample_id, sample.subset, sample.start_frame, sample.end_frame) == \
               (item.sample_id, name, item.start, item.end)
        check_segments(sample)
        text = text_of(sample.instruction)
        if spec.prompt is not None:
            assert sample.instruction[0] == Segment(text=spec.prompt) and len(sample.instruction) > 1
        else:  # its words are the annotation's, in order, images standing for object phrases
            assert item.window is not None and all(s.text in item.window.text for s in sample.instruction if s.text)
            assert text == item.window.text or "<img>" in text
        if spec.made_from == WINDOWS:
            assert sample.source_text == item.window.text and sample.task == item.window.task


@pytest.fixture(scope="module")
def kit():
    """A base-level suite kit of the fixture, without calvin_env (the fixture cannot build it): VGR goals are
    dataset frames, as with --allow-fallback."""
    mp = pytest.MonkeyPatch()
    mp.setattr(sim_render, "sim_available", lambda: False)
    config = BuildConfig(num_sequences=2, allow_fallback=True)
    plan = {s: eval_sequences(2) for s in config.subsets}
    try:
        yield kit_module.prepare(FIXTURE, open_calvin(FIXTURE), config, plan)
    finally:
        mp.undo()


@pytest.mark.parametrize("name", [n for n in names() if get(n).suite_row is not None])
def test_every_subset_with_suite_rows_builds_a_chain_on_the_fixture(name, kit):
    spec = get(name)
    assert name in SUITE_SUBSETS and callable(row_builder(name))
    seq = eval_sequences(2)[1]
    row = build_sequence(kit, seq, name)
    assert row.subset == name and row.tasks == tuple(seq.tasks)
    for position, sub in enumerate(row.subtasks):
        sample = Sample("row", name, sub.task, sub.source_text, 0, 0, sub.instruction)
        check_segments(sample)
        assert not sample.frames()  # a suite is self-contained: images inline, never frame references
        fell_back = sub.instruction == (Segment(text=sub.source_text),)
        if spec.prompt is not None and not fell_back:
            assert sub.instruction[0] == Segment(text=spec.prompt)
        elif spec.prompt is None:
            assert all(s.text in sub.source_text for s in sub.instruction if s.text)
    if name != "lang":  # the control is text only; every other subset shows images on the fixture
        assert any(sub.images for sub in row.subtasks)
    again = build_sequence(kit, seq, name)  # one generator per subtask: the same row again
    assert [s.instruction for s in again.subtasks] == [s.instruction for s in row.subtasks]


def test_the_canonical_order_is_the_registrys_everywhere():
    from oe_bench.evaluate.report import display
    from oe_bench.show import image_height

    assert config_SUBSETS == names() == ("lang", "vos", "oif", "vdl", "vgr")
    assert SUITE_SUBSETS == registry.with_suite_rows() == config_SUBSETS
    assert ConvertConfig(subsets=("vgr", "lang")).subsets == ("lang", "vgr")
    assert BuildConfig(subsets=("vgr", "vdl", "lang")).subsets == ("lang", "vdl", "vgr")
    assert [display(s) for s in names()] == ["Lang", "VOS", "OIF", "VDL", "VGR"]
    assert image_height("vos") == 64 and image_height("vgr") == 190
    # The suites' RNG streams stay those they were built with (lang 0, vos 1, oif 2, vgr 3, vdl 4).
    assert [get(s).stream for s in ("lang", "vos", "oif", "vgr", "vdl")] == [0, 1, 2, 3, 4]
    first = subtask_rng(0, 5, "vgr", 2).integers(1 << 30)
    assert first == np.random.default_rng([0, 5, 3, 2]).integers(1 << 30)


# -- a subset added at run time: one module's worth of code and one register() line ---------------------

ECHO_PROMPT = "say back: "


def _echo(item: PlanItem, rng: np.random.Generator, ctx: BuildContext) -> Sample:
    w = item.window
    return Sample(item.sample_id, item.subset, w.task, w.text, item.start, item.end,
                  (Segment(text=ECHO_PROMPT), Segment(text=w.text.upper()), Segment(frame=item.start)))


def test_a_subset_registered_at_run_time_goes_through_a_conversion(tmp_path):
    register(Subset("echo", "Echo", _echo, prompt=ECHO_PROMPT))
    try:
        config = ConvertConfig(subsets=("echo", "lang"), fractions={"echo": 1.0, "lang": 0.5})
        assert config.subsets == ("lang", "echo")  # after the built-in ones
        manifest = convert(FIXTURE / "validation", tmp_path / "val", config)["validation"]
        split = open_calvin(FIXTURE / "validation")["validation"]
        assert manifest["counts"]["samples"]["echo"] == len(split.windows)
        table = pa.concat_tables(pa.ipc.open_file(pa.memory_map(str(p))).read_all()
                                 for p in sorted((tmp_path / "val" / layout.SAMPLES_DIR / "echo").glob("*.arrow")))
        texts = {w.index: w for w in split.windows}
        for row in table.to_pylist():
            window = texts[int(row["sample_id"].split("-")[1])]
            assert [s["text"] for s in row["instruction"][:2]] == [ECHO_PROMPT, window.text.upper()]
            assert row["instruction"][2]["frame"] == window.start == row["start_frame"]
        with pytest.raises(ValueError, match="already registered"):
            register(Subset("echo", "Echo", _echo))
    finally:
        unregister("echo")
    assert "echo" not in names()
    with pytest.raises(Exception, match="unknown subset"):
        ConvertConfig(subsets=("echo",))
