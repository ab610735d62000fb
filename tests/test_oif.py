"""OIF builder: `follow the command in <img>` with the annotation rendered into a PNG; training vs held-out styles."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pyarrow as pa
import pytest

from oe_bench.build import BuildConfig, build_suite
from oe_bench.suite import open_suite
from oe_data.config import ConvertConfig
from oe_data.convert import convert
from oe_data.errors import ConfigError, OEWarning
from oe_data.subsets import oif, registry
from oe_data.subsets.base import BuildContext, PlanItem
from oe_data.records import Window
from oe_data.render import TextRenderer, TextStyleConfig, backgrounds
from oe_data.render.fonts import HELD_OUT_HANDWRITING, PLAIN_FAMILIES, TRAINING_HANDWRITING
from oe_data.schema import SAMPLES, sample_to_row

WINDOW = Window(index=42, start=100, end=164, task="open_drawer", text="pull the handle to open the drawer", episode=1, scene="D")


def item(window: Window | None = WINDOW) -> PlanItem:
    return PlanItem("oif", 100, 164, 1, "D", window)


def decode(png: bytes) -> np.ndarray:
    # Decoded here with OpenCV directly, not through oe_data.images, so the test does not trust the codec.
    return cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def test_sample_fields_and_segments():
    ctx = BuildContext(ConvertConfig(oif_style="plain"))
    sample = oif.build(item(), np.random.default_rng(0), ctx)
    assert sample.sample_id == "oif-0000042" and sample.subset == "oif"
    assert (sample.task, sample.source_text) == ("open_drawer", "pull the handle to open the drawer")
    assert (sample.start_frame, sample.end_frame) == (100, 164)
    text, image = sample.instruction
    assert text.text == "follow the command in " and image.image[:8] == b"\x89PNG\r\n\x1a\n"
    assert sample.frames() == []
    # The PNG is lossless: it decodes to exactly what the plain renderer draws with the same RNG.
    expected = TextRenderer(TextStyleConfig(style="plain")).render(WINDOW.text, np.random.default_rng(0))
    assert np.array_equal(decode(image.image), expected.image)
    pa.Table.from_pylist([sample_to_row(sample)], schema=SAMPLES)  # fits the samples schema


def test_same_seed_gives_identical_bytes():
    ctx = BuildContext(ConvertConfig())
    a = oif.build(item(), np.random.default_rng(7), ctx)
    b = oif.build(item(), np.random.default_rng(7), ctx)
    c = oif.build(item(), np.random.default_rng(8), ctx)
    assert a == b and a.instruction[1].image == b.instruction[1].image
    assert c.instruction[1].image != a.instruction[1].image


def test_renderer_from_resources_is_used():
    renderer = TextRenderer(TextStyleConfig(style="hard", size=128))
    ctx = BuildContext(ConvertConfig(oif_style="plain"), resources={"text_renderer": renderer})
    image = decode(oif.build(item(), np.random.default_rng(0), ctx).instruction[1].image)
    assert image.shape == (128, 128, 3)
    assert image.reshape(-1, 3).std(axis=0).max() > 1.0  # a hard background, not a flat plain one


def test_style_option_is_honoured():
    flat = BuildContext(SimpleNamespace(oif_style="plain"))
    for seed in range(4):
        image = decode(oif.build(item(), np.random.default_rng(seed), flat).instruction[1].image)
        corners = image[[0, 0, -1, -1], [0, -1, 0, -1]]
        assert (corners == corners[0]).all()  # plain: one solid background colour
    with pytest.raises(ConfigError):
        oif.build(item(), np.random.default_rng(0), BuildContext(SimpleNamespace(oif_style="fancy")))


def test_raw_segment_is_skipped_and_registry_points_here():
    assert oif.build(item(None), np.random.default_rng(0), BuildContext(ConvertConfig())) is None
    assert registry.get("oif").build is oif.build



def test_png_bytes_are_identical_across_fresh_renderers():
    ctx_a = BuildContext(ConvertConfig(), resources={"text_renderer": TextRenderer(TextStyleConfig())})
    ctx_b = BuildContext(ConvertConfig(), resources={"text_renderer": TextRenderer(TextStyleConfig())})
    for seed in range(3):
        a = oif.build(item(), np.random.default_rng(seed), ctx_a).instruction[1].image
        b = oif.build(item(), np.random.default_rng(seed), ctx_b).instruction[1].image
        assert a == b


TRAINING_FONTS = set(PLAIN_FAMILIES) | set(TRAINING_HANDWRITING)
TRAINING_BACKGROUNDS = set(backgrounds.PLAIN) | set(backgrounds.HARD)


def test_every_built_sample_records_a_training_style():
    ctx = BuildContext(ConvertConfig())  # the default conversion: mixed
    drawn = [dict(oif.build(item(), np.random.default_rng(seed), ctx).provenance) for seed in range(40)]
    assert {p["style"] for p in drawn} == {"plain", "hard"}
    assert {p["font"] for p in drawn} <= TRAINING_FONTS and {p["background"] for p in drawn} <= TRAINING_BACKGROUNDS
    assert len({p["background"] for p in drawn}) >= 5


def test_text_no_font_can_draw_skips_the_sample_with_one_warning():
    window = Window(index=7, start=0, end=10, task="open_drawer", text="open the \u0378 drawer", episode=0, scene="D")
    with pytest.warns(OEWarning, match=r"annotation 7 skipped: .*U\+0378") as caught:
        assert oif.build(PlanItem("oif", 0, 10, 0, "D", window), np.random.default_rng(0), BuildContext(ConvertConfig())) is None
    assert all("\n" not in str(w.message) for w in caught)


@pytest.fixture(scope="module")
def converted(calvin_root, tmp_path_factory):
    """calvin_root converted with the default OIF style, every window rendered."""
    out = tmp_path_factory.mktemp("oif-styles") / "shards"
    return out, convert(calvin_root, out, ConvertConfig(subsets=("oif",), fractions={"oif": 1.0}))


@pytest.fixture(scope="module")
def hard_suite(calvin_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("oif-suite") / "hard"
    return out, build_suite(calvin_root, out, BuildConfig(level="hard", num_sequences=3, subsets=("oif",), allow_fallback=True))


def test_default_conversion_draws_only_training_styles(converted):
    out, manifests = converted
    for split, m in manifests.items():
        drawn = m["counts"]["drawn"]["oif"]
        rows = sum(pa.ipc.open_file(p).read_all().num_rows for p in sorted((out / split / "samples" / "oif").glob("*.arrow")))
        # Every written sample's provenance is counted: the style tally adds up to the rows on disk.
        assert sum(drawn["style"].values()) == m["counts"]["samples"]["oif"] == rows > 0
        assert set(drawn["style"]) <= {"plain", "hard"}
        assert set(drawn["font"]) <= TRAINING_FONTS and set(drawn["background"]) <= TRAINING_BACKGROUNDS
        listed = m["oif"]
        assert listed["style"] == "mixed" and not listed["held_out"]
        assert [s["set"] for s in listed["sets"]] == ["plain", "hard"] and not any(s["held_out"] for s in listed["sets"])
        assert set(drawn["font"]) <= {f for s in listed["sets"] for f in s["font_families"]}
        assert set(drawn["background"]) <= {b for s in listed["sets"] for b in s["backgrounds"]}


def test_suite_and_conversion_manifests_state_disjoint_styles(converted, hard_suite):
    _, manifests = converted
    out, suite_manifest = hard_suite
    held = suite_manifest["assets"]["oif_styles"]
    assert held["held_out"] and [s["set"] for s in held["sets"]] == ["heldout"]
    held_fonts, held_kinds = set(held["sets"][0]["font_families"]), set(held["sets"][0]["backgrounds"])
    assert held_kinds == set(backgrounds.HELD_OUT) and held_fonts <= set(HELD_OUT_HANDWRITING)
    for m in manifests.values():
        train = m["oif"]["sets"]
        assert not held_fonts & {f for s in train for f in s["font_families"]}
        assert not held_kinds & {b for s in train for b in s["backgrounds"]}
    tallies = suite_manifest["assets"]["tallies"]
    assert set(tallies["oif_fonts"]) <= held_fonts and set(tallies["oif_backgrounds"]) <= held_kinds
    for r in open_suite(out).sequences("oif"):
        for sub in r.subtasks:
            p = sub.provenance
            assert p["style"] == "heldout" and p["background"] in held_kinds
            assert p["font"] in held_fonts or p["handwriting_effect"]  # the effect only when no held-out font is installed
