"""The scene-state detector: its boxes land on the objects in real simulator renders and in the fixture."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fixtures import CALVIN_TINY
from oe_data.detect.base import Detection, Detector, FrameContext
from oe_data.detect.scene_state import SceneStateDetector
from oe_data.errors import SourceError
from oe_data.sources.calvin import scene as cs

COLOURS = ("red", "blue", "pink")


def colour_masks(rgb: np.ndarray) -> dict[str, np.ndarray]:
    """Pixels of each block colour (red (1,0,0), blue (0,0,1), pink (1,0,1) under the simulator's lighting)."""
    r, g, b = (rgb[..., k].astype(int) for k in range(3))
    dark_g = g < 50
    return {
        "red": (r > 90) & dark_g & (b < 50),
        "blue": (b > 90) & dark_g & (r < 50),
        "pink": (r > 90) & (b > 90) & dark_g & (np.abs(r - b) < 50),
    }


def handle_grey(rgb: np.ndarray) -> np.ndarray:
    """The dark grey of the drawer and door handles."""
    px = rgb.astype(int)
    return (px.max(-1) - px.min(-1) < 25) & (px[..., 0] > 40) & (px[..., 0] < 130)


def wood(rgb: np.ndarray) -> np.ndarray:
    px = rgb.astype(int)
    return (px[..., 0] > px[..., 1]) & (px[..., 1] > px[..., 2]) & (px[..., 0] - px[..., 2] > 25)


def frames(root: Path, step: int):
    """(image, context) for every `step`-th frame of both splits; the scene comes from scene_info (validation: D)."""
    info = np.load(root / "training" / "scene_info.npy", allow_pickle=True).item()
    for split in ("training", "validation"):
        for start, end in np.load(root / split / "ep_start_end_ids.npy"):
            for i in range(int(start), int(end) + 1, step):
                scene = "calvin_scene_D"
                if split == "training":
                    scene = next(s for s, (a, b) in info.items() if a <= i <= b)
                with np.load(root / split / f"episode_{i:07d}.npz") as z:
                    image, scene_obs, robot_obs = z["rgb_static"], z["scene_obs"], z["robot_obs"]
                yield image, FrameContext(i, scene, scene_obs, robot_obs)


def crop(image: np.ndarray, box) -> np.ndarray:
    x0, y0, x1, y1 = (int(round(v)) for v in box)
    return image[y0:y1, x0:x1]


def block_crops(root: Path, step: int, detector: SceneStateDetector):
    """(scene, colour, own-colour fraction, dominant block colour) for every detected block crop."""
    names = [f"{c}_block" for c in COLOURS]
    out = []
    for image, ctx in frames(root, step):
        for det in detector.detect([image], names, [ctx])[0]:
            masks = colour_masks(crop(image, det.box))
            counts = {c: int(m.sum()) for c, m in masks.items()}
            colour = det.object.split("_")[0]
            out.append((ctx.scene, colour, counts[colour] / max(masks[colour].size, 1), max(counts, key=counts.get)))
    return out


def check_blocks(rows, min_dominant: float, min_filled: float) -> None:
    assert {c for _, c, _, _ in rows} == set(COLOURS) and len({s for s, _, _, _ in rows}) == 4
    dominant = np.mean([d == c for _, c, _, d in rows])
    filled = np.mean([f >= 0.25 for _, _, f, _ in rows])
    assert dominant >= min_dominant, dominant
    assert filled >= min_filled, filled
    for scene in {s for s, _, _, _ in rows}:  # the slot remap is right in every scene
        own = [d == c for s, c, _, d in rows if s == scene]
        assert np.mean(own) >= min_dominant - 0.05, scene


def check_drawer(root: Path, step: int) -> None:
    det = SceneStateDetector()
    n = 0
    for image, ctx in frames(root, step):
        found = {d.object: d.box for d in det.detect([image], ["drawer", "drawer_handle"], [ctx])[0]}
        drawer, handle = found["drawer"], found["drawer_handle"]
        assert drawer[0] <= handle[0] and drawer[1] <= handle[1] and drawer[2] >= handle[2] and drawer[3] >= handle[3]
        assert wood(crop(image, drawer)).mean() >= 0.25, ctx.frame_index
        assert handle_grey(crop(image, handle)).mean() >= 0.25, ctx.frame_index
        # control: the same box 40 px higher shows the desk, not the handle
        high = (handle[0], handle[1] - 40, handle[2], handle[3] - 40)
        assert handle_grey(crop(image, high)).mean() < 0.1, ctx.frame_index
        n += 1
    assert n > 20


# -- on calvin_sim_mini (real simulator renders) -------------------------------------------------


def test_block_crops_real_renders(sim_mini):
    rows = block_crops(sim_mini, 3, SceneStateDetector(max_gripper_overlap=0.0))
    assert len(rows) > 300
    check_blocks(rows, min_dominant=0.98, min_filled=0.95)
    # Without the gripper filter, crops the arm covers come in (measured 0.88 dominant vs 0.997).
    unfiltered = block_crops(sim_mini, 3, SceneStateDetector())
    assert np.mean([d == c for _, c, _, d in unfiltered]) < 0.93


def test_slot_remap_matters_real_renders(sim_mini):
    """Reading scene A's first slot as red (the documented order) finds the pink block there."""
    hits = {"pink": 0, "red": 0}
    for image, ctx in frames(sim_mini, 6):
        if ctx.scene != "calvin_scene_A":
            continue
        obs = ctx.scene_obs.copy()
        if cs.block_behind_door(ctx.scene, obs, "pink"):
            continue
        naive = obs.copy()
        naive[18:24] = obs[6:12]  # what a reader without the remap calls "red"
        box = cs.object_boxes("calvin_scene_A", naive)["pink_block"]
        masks = colour_masks(crop(image, box.as_tuple()))
        hits["pink"] += int(masks["pink"].sum())
        hits["red"] += int(masks["red"].sum())
    assert hits["pink"] > 5 * hits["red"]


def test_hidden_blocks_real_renders(sim_mini):
    det = SceneStateDetector(keep_hidden=True)
    hidden, shown = [], []
    for image, ctx in frames(sim_mini, 4):
        boxes = det.boxes(ctx)
        for c in COLOURS:
            box = boxes[f"{c}_block"]
            if box.area > 0 and box.gripper_overlap == 0.0:
                frac = colour_masks(crop(image, box.as_tuple()))[c].mean()
                (hidden if box.hidden else shown).append(frac)
    assert len(hidden) > 50
    assert np.mean(hidden) < 0.1 < 0.4 < np.mean(shown)


def test_drawer_box_real_renders(sim_mini):
    check_drawer(sim_mini, 8)


# -- on the committed fixture (drawn by fixtures/generate_calvin.py) -----------------------------


def test_block_crops_fixture():
    rows = block_crops(CALVIN_TINY, 3, SceneStateDetector(max_gripper_overlap=0.0))
    assert len(rows) > 300
    check_blocks(rows, min_dominant=0.95, min_filled=0.93)


def test_hidden_blocks_fixture():
    det = SceneStateDetector(keep_hidden=True)
    hidden = []
    for image, ctx in frames(CALVIN_TINY, 3):
        for c in COLOURS:
            box = det.boxes(ctx)[f"{c}_block"]
            if box.hidden:
                hidden.append(colour_masks(crop(image, box.as_tuple()))[c].mean())
    assert hidden and max(hidden) < 0.05


def test_drawer_box_fixture():
    check_drawer(CALVIN_TINY, 8)


# -- the detector contract -----------------------------------------------------------------------


def _context(scene="calvin_scene_D", index=7) -> FrameContext:
    obs = np.zeros(24)
    slots = cs.block_slots(scene)
    obs[slots["red"]] = (0.1, -0.1, 0.46, 0, 0, 0.3)
    obs[slots["blue"]] = (-0.3, -0.08, 0.46, 0, 0, 0)
    obs[slots["pink"]] = (0.05, 0.09, 0.46, 0, 0, 0)  # on the shelf behind the door (slider at 0)
    robot = np.zeros(15)
    robot[:6] = (0.1, -0.1, 0.52, np.pi, 0.0, 1.5)  # just above the red block
    return FrameContext(index, scene, obs, robot)


def test_protocol_and_names():
    det = SceneStateDetector()
    assert all(hasattr(det, k) for k in Detector.__annotations__) and callable(det.detect)  # the protocol's members
    assert det.name == "scene-state" and det.needs_weights is False
    out = det.detect([None, None], ["block_red", "sliding door", "cup", "red_block", "drawer"], [_context(), _context()])
    assert len(out) == 2
    assert [d.object for d in out[0]] == ["red_block", "slider", "drawer"]  # aliases, unknown names dropped, de-duplicated
    assert all(isinstance(d, Detection) and d.score == 1.0 for d in out[0])
    with pytest.raises(ValueError):
        det.detect([None], ["drawer"], [])


def test_filters():
    ctx = _context()
    names = ["red_block", "blue_block", "pink_block", "lightbulb"]
    got = {d.object for d in SceneStateDetector().detect([None], names, [ctx])[0]}
    assert got == {"red_block", "blue_block", "lightbulb"}  # pink is behind the door
    got = {d.object for d in SceneStateDetector(keep_hidden=True, keep_clipped=False).detect([None], names, [ctx])[0]}
    assert got == {"red_block", "blue_block", "pink_block"}  # the D bulb is cut by the top border
    got = {d.object for d in SceneStateDetector(max_gripper_overlap=0.5).detect([None], names, [ctx])[0]}
    assert "red_block" not in got and "blue_block" in got


def test_pad_and_resized_images():
    ctx = _context()
    plain = SceneStateDetector().detect([None], ["blue_block"], [ctx])[0][0].box
    padded = SceneStateDetector(pad=4).detect([None], ["blue_block"], [ctx])[0][0].box
    assert np.allclose(np.subtract(padded, plain), (-4, -4, 4, 4))
    big = SceneStateDetector().detect([np.zeros((400, 300, 3), np.uint8)], ["blue_block"], [ctx])[0][0].box
    assert np.allclose(big, (plain[0] * 1.5, plain[1] * 2, plain[2] * 1.5, plain[3] * 2))


def test_bad_context_names_the_frame():
    ctx = FrameContext(42, "calvin_scene_D", np.zeros(20), np.zeros(15))
    with pytest.raises(SourceError, match=r"\[42\]: scene_obs must have shape"):
        SceneStateDetector().detect([None], ["drawer"], [ctx])
