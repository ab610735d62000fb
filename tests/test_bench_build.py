"""oe-bench build / info / show on calvin_sim_mini: CALVIN's chains, base vs hard assets, fallbacks, determinism."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from oe_bench import assets
from oe_bench.build import BuildConfig, build_suite
from oe_bench.initial_state import initial_env_state
from oe_bench.sim_render import CameraMove
from oe_bench.show import CELL_W, LABEL_W, PAD, goal_sheet, image_height, sequence_sheet
from oe_bench.suite import SUBSETS, open_suite
from oe_bench.tasks import EVAL_SENTENCES
from oe_data import images
from oe_data.errors import ConfigError, SourceError
from oe_data.subsets.oif import PROMPT as OIF_PROMPT
from oe_data.objects.filters import crop_bounds
from oe_data.sources.calvin import open_calvin

N = 6
D = "calvin_scene_D"
OTHER = {"calvin_scene_A", "calvin_scene_B", "calvin_scene_C"}


@pytest.fixture(scope="module")
def built(sim_mini, tmp_path_factory):
    root = tmp_path_factory.mktemp("suites")
    for level in ("base", "hard"):
        build_suite(sim_mini, root / level, BuildConfig(level=level, num_sequences=N, allow_fallback=True))
    return root


@pytest.fixture(scope="module")
def splits(sim_mini):
    return open_calvin(sim_mini)


def _decoded(seg_bytes: bytes) -> np.ndarray:
    return images.decode(seg_bytes).astype(np.int16)


def test_chains_are_calvins_with_exact_reset_states(built, shared_calvin):
    reference = json.loads((shared_calvin / "eval_sequences.json").read_text())
    s = open_suite(built / "base")
    assert s.subsets == SUBSETS
    for type_ in SUBSETS:
        rows = list(s.sequences(type_))
        assert [r.sequence_id for r in rows] == list(range(N))  # paired: every type renders the same chains
        for r in rows:
            state, chain = reference[r.sequence_id]
            assert r.initial_state == state and list(r.tasks) == chain
            robot, scene = initial_env_state(state)
            np.testing.assert_array_equal(r.robot_obs, robot)
            np.testing.assert_array_equal(r.scene_obs, scene)
            assert [sub.source_text for sub in r.subtasks] == [EVAL_SENTENCES[t] for t in chain]
    lang = s.sequence(0, "lang")
    assert [sub.text for sub in lang.subtasks] == [EVAL_SENTENCES[t] for t in lang.tasks]


def test_base_demos_are_scene_d_frames(built, splits):
    s = open_suite(built / "base")
    seen = 0
    for type_ in ("vdl",):
        for r in s.sequences(type_):
            for sub in r.subtasks:
                p = sub.provenance
                if p.get("fallback") == "lang":
                    assert sub.text == sub.source_text
                    continue
                if p.get("fallback") == "other-scene":
                    assert p["scene"] in OTHER  # documented and recorded; checked below against the manifest
                    continue
                assert p["scene"] == D and p["split"] == "validation" and "view" not in p
                assert p["frames"][-1] == p["end"]
                for frame, img in zip(p["frames"], sub.images):
                    truth = splits["validation"].read(frame, ("rgb_static",))["rgb_static"].astype(np.int16)
                    assert np.abs(_decoded(img) - truth).mean() < 2.5  # JPEG q95 of that very frame
                seen += 1
    assert seen >= 2


def test_hard_demos_are_replays_rendered_from_moved_cameras(built, splits):
    s = open_suite(built / "hard")
    seen = 0
    for r in s.sequences("vdl"):
        for sub in r.subtasks:
            p = sub.provenance
            if p.get("fallback") == "lang":
                continue
            assert p["scene"] in OTHER or p.get("fallback") == "other-scene"
            assert p["render"].startswith("calvin_env replay") and not CameraMove(**p["camera_move"]).is_identity
            assert isinstance(p["replay_solved"], bool) and len(sub.images) == len(p["frames"]) == 4
            split = splits[p["split"]]
            for frame, img in zip(p["frames"], sub.images):
                got = _decoded(img)
                assert got.shape == (200, 200, 3)
                assert np.abs(got - split.read(frame, ("rgb_static",))["rgb_static"]).mean() > 8  # not the recorded view
            seen += 1
    assert seen >= 5
    tally = s.manifest["assets"]["tallies"]["vdl_replays"]
    assert sum(tally.values()) == seen and tally.get("solved", 0) >= seen // 2


def test_every_vgr_goal_of_both_suites_is_accepted_by_the_oracle(built, sim_mini):
    from oe_bench.goal_check import check_goals

    for level in ("base", "hard"):
        checks = check_goals(open_suite(built / level), sim_mini)
        assert checks and all(c.accepted for c in checks), [c for c in checks if not c.accepted]


def test_view_changes_never_swap_left_and_right():
    rgb = np.zeros((200, 200, 3), np.uint8)
    rgb[:, :70, 0] = 255  # red on the left
    rgb[:, 130:, 2] = 255  # blue on the right
    rng = np.random.default_rng(3)
    for _ in range(40):
        view = assets.draw_view(rng)
        out = assets.apply_view(rgb, view).astype(float)
        xs = np.arange(200)
        red_x = (out[..., 0].sum(0) * xs).sum() / out[..., 0].sum()
        blue_x = (out[..., 2].sum(0) * xs).sum() / out[..., 2].sum()
        assert red_x < 100 < blue_x or view["kind"] == "wrist", view


def test_vos_base_crops_are_evaluation_frames_and_hard_ones_are_not(built, splits):
    base, hard = open_suite(built / "base"), open_suite(built / "hard")
    cfg = assets.SUITE_POOL
    base_images = []
    for r in base.sequences("vos"):
        for sub in r.subtasks:
            shown = [o for o in sub.provenance["objects"] if o.get("fallback") != "text"]
            assert len(sub.images) == len(shown)
            for o, img in zip(shown, sub.images):
                base_images.append(images.decode(img))
                if o.get("fallback"):
                    assert o["fallback"] == "other-scene" and o["scene"] in OTHER
                    continue
                assert o["scene"] == D and o["split"] == "validation"
                x0, y0, x1, y1 = crop_bounds(tuple(o["box"]), 200, 200, cfg)
                frame = splits["validation"].read(o["frame"], ("rgb_static",))["rgb_static"]
                np.testing.assert_array_equal(images.decode(img), frame[y0:y1, x0:x1])  # PNG: exact pixels
    assert base_images
    hard_images = 0
    for r in hard.sequences("vos"):
        for sub in r.subtasks:
            shown = [o for o in sub.provenance["objects"] if o.get("fallback") != "text"]
            assert len(sub.images) == len(shown)
            for o, img in zip(shown, sub.images):
                # Rendered alone in calvin_env from a new viewpoint and light, on a new background.
                assert o["scene"] in OTHER and o["source"] == "render" and o["pixels"] >= 80
                assert o["camera"]["fov_deg"] != 10 and o["background"]
                got = images.decode(img)
                assert 112 <= got.shape[0] == got.shape[1] <= 160
                assert not any(got.shape == b.shape and np.array_equal(got, b) for b in base_images)
                hard_images += 1
    assert hard_images >= 5
    # VOS replaces every object phrase of the sentence with an image and keeps the rest verbatim.
    r = base.sequence(0, "vos")
    sub = r.subtasks[0]  # rotate_blue_block_right: "take the <img> and rotate it to the right"
    assert sub.task == "rotate_blue_block_right" and sub.text == "take the <img> and rotate it to the right"


def test_oif_base_is_plain_and_hard_is_handwritten(built):
    base, hard = open_suite(built / "base"), open_suite(built / "hard")
    for r in base.sequences("oif"):
        for sub in r.subtasks:
            p = sub.provenance
            assert p["style"] == "plain" and p["background"] == "solid"
            assert not p["handwriting_font"] and not p["handwriting_effect"]
            assert sub.instruction[0].text == OIF_PROMPT and images.decode(sub.images[0]).shape == (384, 384, 3)
            assert sub.images[0][:8] == b"\x89PNG\r\n\x1a\n"  # lossless, as training stores OIF images
            assert p["drawn_text"].split() == sub.source_text.split()
    for r in hard.sequences("oif"):
        for sub in r.subtasks:
            p = sub.provenance
            assert p["style"] == "heldout" and p["background"] != "solid"
            assert p["handwriting_font"] or p["handwriting_effect"]


def test_fallbacks_are_recorded_per_subtask(built):
    for level in ("base", "hard"):
        s = open_suite(built / level)
        recorded = {(f["type"], f["sequence_id"], f["position"], f.get("object")): f["fallback"]
                    for f in s.manifest["fallbacks"]}
        found = {}
        for type_ in s.subsets:
            for r in s.sequences(type_):
                for k, sub in enumerate(r.subtasks):
                    if sub.provenance.get("fallback"):
                        found[(type_, r.sequence_id, k, None)] = sub.provenance["fallback"]
                    for o in sub.provenance.get("objects", []):
                        if o.get("fallback"):
                            found[(type_, r.sequence_id, k, o["object"])] = o["fallback"]
        assert found == recorded and found
        demos = s.manifest["assets"]["demos"]
        # sim_mini has no open_drawer window in scene D, nor anywhere a lift of the pink block.
        assert demos["lift_pink_block_table"]["fallback"] == "lang"
        if level == "base":
            assert demos["open_drawer"]["fallback"] == "other-scene"


def test_missing_demos_are_an_error_listing_the_tasks(sim_mini, tmp_path):
    with pytest.raises(SourceError) as err:
        build_suite(sim_mini, tmp_path / "x", BuildConfig(level="base", num_sequences=N, subsets=("vdl", "lang")))
    line = err.value.line()
    assert "\n" not in line and "--allow-fallback" in line
    assert "open_drawer" in line and "lift_pink_block_table" in line and "close_drawer" not in line
    assert not (tmp_path / "x" / "manifest.json").exists()
    # A composed VGR goal needs a demo only for block tasks: articulated ones take their post-task values.
    with pytest.raises(SourceError) as err:
        build_suite(sim_mini, tmp_path / "x", BuildConfig(level="base", num_sequences=N, subsets=("vgr",)))
    line = err.value.line()
    assert "lift_pink_block_table" in line and "open_drawer" not in line and "move_slider_right" not in line


def test_two_builds_are_byte_identical_and_types_are_independent(sim_mini, built, tmp_path):
    config = BuildConfig(level="hard", num_sequences=3, subsets=("vos", "oif", "vgr", "vdl"), allow_fallback=True)
    build_suite(sim_mini, tmp_path / "a", config)
    build_suite(sim_mini, tmp_path / "b", config, workers=2)
    names = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert names == sorted(p.relative_to(tmp_path / "b") for p in (tmp_path / "b").rglob("*") if p.is_file())
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    # A type's rows do not depend on which other types (or how many sequences) were built.
    small, full = open_suite(tmp_path / "a"), open_suite(built / "hard")
    for type_ in ("vos", "oif", "vgr", "vdl"):
        for r in small.sequences(type_):
            other = full.sequence(r.sequence_id, type_)
            assert [s.instruction for s in r.subtasks] == [s.instruction for s in other.subtasks]


def test_disjoint_deals_the_sequences_to_the_types(sim_mini, tmp_path):
    config = BuildConfig(num_sequences=7, subsets=("lang", "vgr"), disjoint=True, allow_fallback=True)
    m = build_suite(sim_mini, tmp_path / "d", config)
    s = open_suite(tmp_path / "d")
    assert s.sequence_ids("lang") == [0, 2, 4, 6] and s.sequence_ids("vgr") == [1, 3, 5]
    assert m["counts"]["vgr"]["sequences"] == 3


def test_object_image_folder_supplies_hard_vos_images(sim_mini, tmp_path):
    folder = tmp_path / "web"
    (folder / "red block").mkdir(parents=True)  # an alias of red_block
    photo = np.zeros((300, 240, 3), np.uint8)
    photo[:, :, 0] = 180
    photo[100:200, 60:180] = (250, 30, 20)
    (folder / "red block" / "photo1.png").write_bytes(images.encode(photo, "png"))
    config = BuildConfig(level="hard", num_sequences=N, subsets=("vos",), object_images=str(folder), allow_fallback=True)
    m = build_suite(sim_mini, tmp_path / "s", config)
    assert m["assets"]["objects"]["red_block"]["source"] == "folder"
    assert m["assets"]["objects"]["drawer"]["source"] == "render" and m["assets"]["objects"]["drawer"]["count"] >= 3
    seen = 0
    for r in open_suite(tmp_path / "s").sequences("vos"):
        for sub in r.subtasks:
            for o, img in zip(sub.provenance["objects"], sub.images):
                if o["object"] == "red_block":
                    assert o["source"] == "folder" and o["file"] == "red block/photo1.png"
                    got = images.decode(img)
                    assert got.shape == (224, 179, 3) and tuple(got[112, 90]) == (250, 30, 20)  # shrunk, not changed
                    seen += 1
                else:
                    assert o["source"] == "render" and o["scene"] in OTHER
    assert seen >= 1
    (folder / "sofa").mkdir()
    with pytest.raises(ConfigError, match="names no object"):
        assets.folder_pool(folder, ["red_block"])


def test_sheet_shows_every_type_of_a_sequence(built):
    s = open_suite(built / "hard")
    sheet = sequence_sheet(s, 2)
    assert sheet.width == LABEL_W + 5 * CELL_W + PAD
    only_lang = sequence_sheet(s, 2, ["lang"])
    assert only_lang.height < sheet.height / 3
    pixels = np.asarray(sheet)
    # The OIF image of subtask 1 is pasted into its cell: the sheet holds its (resized) background colour.
    oif = images.decode(s.sequence(2, "oif").subtasks[0].images[0])
    corner = oif[20, 20].astype(int)
    assert (np.abs(pixels.reshape(-1, 3).astype(int) - corner).sum(1) < 12).sum() > 2000


def test_goal_sheet_shows_base_and_hard_goals_side_by_side(built):
    base, hard = open_suite(built / "base"), open_suite(built / "hard")
    sheet = np.asarray(goal_sheet(base, hard, 5))
    assert sheet.shape[1] == LABEL_W + 5 * CELL_W + PAD
    # Both goal images of subtask 1 (push_blue_block_left) are pasted: their resized pixels occur on the sheet.
    for s in (base, hard):
        goal = images.decode(s.sequence(5, "vgr").subtasks[0].images[0])
        small = cv2.resize(goal, (image_height("vgr"), image_height("vgr")), interpolation=cv2.INTER_CUBIC)
        assert cv2.matchTemplate(sheet, small, cv2.TM_CCOEFF_NORMED).max() > 0.98


def _cli(*args):
    from cli.bench import app

    return CliRunner().invoke(app, [str(a) for a in args])


def test_cli_builds_shows_and_reports(sim_mini, built, tmp_path):
    res = _cli("info", built / "base")
    assert res.exit_code == 0, res.output
    assert "open_drawer" in res.output and "CALVIN" in res.output and "fallbacks" in res.output
    res = _cli("show", built / "base", "--sequence", 1, "--out", tmp_path / "seq.png")
    assert res.exit_code == 0 and images.decode((tmp_path / "seq.png").read_bytes()).shape[1] == sheet_width()
    res = _cli("show", built / "base", "--sequence", 5, "--compare", built / "hard", "--out", tmp_path / "goals.png")
    assert res.exit_code == 0, res.output
    assert images.decode((tmp_path / "goals.png").read_bytes()).shape[0] < 700  # two rows only
    res = _cli("build", sim_mini, "--out", tmp_path / "s", "--num-sequences", 2, "--subsets", "lang,oif")
    assert res.exit_code == 0, res.output
    assert "base suite: lang 2, oif 2 sequences" in res.output
    again = _cli("build", sim_mini, "--out", tmp_path / "s", "--num-sequences", 2, "--subsets", "lang")
    assert again.exit_code == 2 and "--overwrite" in again.stderr


def sheet_width() -> int:
    return LABEL_W + 5 * CELL_W + PAD


@pytest.mark.parametrize("case", ["no-validation", "unknown-level", "empty-object-folder", "unknown-type", "no-sequence"])
def test_bad_input_is_one_line_and_exit_2(case, sim_mini, built, tmp_path):
    out = tmp_path / "out"
    args = {
        "no-validation": ("build", sim_mini / "training", "--out", out, "--level", "hard"),
        "unknown-level": ("build", sim_mini, "--out", out, "--level", "expert"),
        "empty-object-folder": ("build", sim_mini, "--out", out, "--level", "hard", "--object-images", tmp_path),
        "unknown-type": ("build", sim_mini, "--out", out, "--subsets", "lang,smell"),
        "no-sequence": ("show", built / "base", "--sequence", 999, "--out", out / "x.png"),
    }[case]
    expected = {
        "no-validation": "has no validation/ split", "unknown-level": "unknown level 'expert'",
        "empty-object-folder": "holds no images", "unknown-type": "unknown subset(s) smell",
        "no-sequence": "holds no sequence 999",
    }[case]
    res = _cli(*args)
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0], res.stderr
    assert not (out / "manifest.json").exists()

