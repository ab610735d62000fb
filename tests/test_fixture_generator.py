"""The CALVIN fixture generator: byte-identical per seed, exactly CALVIN's on-disk format, consistent content."""

from __future__ import annotations

import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml

from fixtures import CALVIN_TINY
from fixtures.generate_calvin import LIGHT, GeneratorConfig, episode_plan, generate, simulate_episode
from oe_data.errors import ConfigError
from oe_data.sources.calvin import scene as cs

ROOT = Path(__file__).resolve().parents[1]
TINY = GeneratorConfig(
    training=(("calvin_scene_C", 1),), validation=1, behaviours_train=1, behaviours_val=1, windows_val=(2, 2)
)
META = {
    "training": {"ep_start_end_ids.npy", "ep_lens.npy", "scene_info.npy", "statistics.yaml",
                 ".hydra/merged_config.yaml", "lang_annotations/auto_lang_ann.npy"},
    "validation": {"ep_start_end_ids.npy", "ep_lens.npy", "statistics.yaml", ".hydra/merged_config.yaml",
                   "lang_annotations/auto_lang_ann.npy", "lang_annotations/embeddings.npy"},
}


def files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def pickled(path: Path):
    return np.load(path, allow_pickle=True).item()


def episodes(split: Path):
    for start, end in np.load(split / "ep_start_end_ids.npy"):
        yield [np.load(split / f"episode_{i:07d}.npz") for i in range(int(start), int(end) + 1)]


def scene_of(root: Path, split: str, frame: int) -> str:
    if split == "validation":
        return "calvin_scene_D"
    info = pickled(root / "training" / "scene_info.npy")
    return next(s for s, (a, b) in info.items() if a <= frame <= b)


# -- determinism and options ---------------------------------------------------------------------


def test_same_seed_same_bytes(tmp_path):
    a = files(generate(tmp_path / "a", seed=3, config=TINY))
    (tmp_path / "b" / "training").mkdir(parents=True)
    (tmp_path / "b" / "training" / "stale.npz").write_bytes(b"old")  # a previous root is replaced, not merged
    b = files(generate(tmp_path / "b", seed=3, config=TINY))
    assert a.keys() == b.keys() and len(a) > 100
    assert [k for k in a if a[k] != b[k]] == []
    assert not (tmp_path / "b.partial").exists()


def test_other_seed_other_episodes():
    kinds = ["slider", "lift"]
    one, two = (simulate_episode("calvin_scene_A", kinds, TINY, (s, 0, 0)) for s in (3, 4))
    same = simulate_episode("calvin_scene_A", kinds, TINY, (3, 0, 0))
    assert np.array_equal(np.stack([w.obs for w in one.frames]), np.stack([w.obs for w in same.frames]))
    assert not np.array_equal(one.frames[0].obs, two.frames[0].obs)


def test_committed_fixture_first_frames_reproduce():
    """Cheap golden check (default suite): the first frames of the committed fixture are exactly what this machine
    renders with the libraries pinned in constraints.txt (OpenCV's rasteriser changes pixels between versions)."""
    import io
    import itertools

    from fixtures.calvin_motion import BEHAVIOURS
    from fixtures.calvin_render import Renderer
    from fixtures.calvin_writer import _frame_arrays

    config = GeneratorConfig()
    scene = episode_plan(config)["training"][0]
    order = list(BEHAVIOURS)
    np.random.default_rng((0, 0, 99)).shuffle(order)
    kinds = list(itertools.islice(itertools.cycle(order), config.behaviours_train + 3))
    episode = simulate_episode(scene, kinds, config, (0, 0, 0))
    episode.frames = episode.frames[:4]
    for fid, arrays in enumerate(_frame_arrays(episode, Renderer(scene))):
        committed = CALVIN_TINY / "training" / f"episode_{fid:07d}.npz"
        with np.load(committed) as npz:
            for key, value in arrays.items():
                assert np.array_equal(npz[key], value), (fid, key, np.abs(npz[key].astype(float) - value).max())
        fresh = io.BytesIO()
        np.savez_compressed(fresh, **arrays)
        assert fresh.getvalue() == committed.read_bytes(), fid


@pytest.mark.slow
def test_committed_fixture_is_seed_0(tmp_path):
    """Golden file: the committed fixtures/calvin_tiny is exactly generate(seed=0, scale=1)."""
    fresh = files(generate(tmp_path / "root", seed=0, scale=1))
    committed = files(CALVIN_TINY)
    assert fresh.keys() == committed.keys()
    assert [k for k in fresh if fresh[k] != committed[k]] == []


def test_scale_multiplies_episodes():
    base, double = episode_plan(GeneratorConfig()), episode_plan(GeneratorConfig(), scale=3)
    assert base["training"] == ["calvin_scene_B", "calvin_scene_C", "calvin_scene_A", "calvin_scene_A"]
    assert len(double["training"]) == 12 and double["validation"] == ["calvin_scene_D"] * 6
    with pytest.raises(ConfigError):
        episode_plan(GeneratorConfig(), scale=0)


def test_refuses_a_folder_that_is_not_a_dataset_root(tmp_path):
    (tmp_path / "notes.txt").write_text("keep me")
    with pytest.raises(ConfigError, match="notes.txt"):
        generate(tmp_path, config=TINY)
    assert (tmp_path / "notes.txt").read_text() == "keep me"


def test_cli_entry_point(tmp_path):
    out = subprocess.run([sys.executable, "-m", "fixtures.generate_calvin", "--help"], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0 and "--scale" in out.stdout and "--seed" in out.stdout
    (tmp_path / "a_file").write_text("keep me")
    with pytest.raises(ConfigError, match="a_file: exists and is not a folder"):
        generate(tmp_path / "a_file", config=TINY)
    out = subprocess.run([sys.executable, "-m", "fixtures.generate_calvin", "--out", str(tmp_path / "a_file"), "--scale", "0"],
                         cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 2 and out.stderr.strip() == "error: scale must be >= 1, got 0"
    assert (tmp_path / "a_file").read_text() == "keep me"


# -- the format equals calvin_sim_mini's (the real simulator's output) ---------------------------


def test_layout_and_metadata_match_sim_mini(sim_mini):
    for split, names in META.items():
        for root in (sim_mini, CALVIN_TINY):
            present = {str(p.relative_to(root / split)) for p in (root / split).rglob("*") if p.is_file()}
            assert {n for n in present if not n.startswith("episode_")} == names, (root, split)
        for name in ("ep_start_end_ids.npy", "ep_lens.npy"):
            ours, real = np.load(CALVIN_TINY / split / name), np.load(sim_mini / split / name)
            assert ours.dtype == real.dtype == np.int64 and ours.ndim == real.ndim
        ids = np.load(CALVIN_TINY / split / "ep_start_end_ids.npy")
        assert np.array_equal(np.load(CALVIN_TINY / split / "ep_lens.npy"), ids[:, 1] - ids[:, 0] + 1)
        npz = sorted(p.name for p in (CALVIN_TINY / split).glob("episode_*.npz"))
        assert npz == [f"episode_{i:07d}.npz" for s, e in ids for i in range(s, e + 1)]


def test_frame_files_match_sim_mini(sim_mini):
    real = zipfile.ZipFile(sim_mini / "training" / "episode_0000000.npz")
    for path in (CALVIN_TINY / "training" / "episode_0000000.npz", CALVIN_TINY / "validation" / "episode_0000000.npz"):
        ours = zipfile.ZipFile(path)
        assert [i.filename for i in ours.infolist()] == [i.filename for i in real.infolist()]
        assert {i.compress_type for i in ours.infolist()} == {zipfile.ZIP_DEFLATED}
        with np.load(path) as a, np.load(sim_mini / "training" / "episode_0000000.npz") as b:
            for key in b.files:
                assert (a[key].shape, a[key].dtype) == (b[key].shape, b[key].dtype), key


def test_annotations_match_sim_mini(sim_mini):
    for split in ("training", "validation"):
        ours = pickled(CALVIN_TINY / split / "lang_annotations" / "auto_lang_ann.npy")
        real = pickled(sim_mini / split / "lang_annotations" / "auto_lang_ann.npy")
        assert ours.keys() == real.keys() and ours["info"].keys() == real["info"].keys()
        assert ours["language"].keys() == real["language"].keys()
        assert ours["info"]["episodes"] == [] and isinstance(ours["info"]["indx"], list)
        assert all(type(w) is tuple and all(type(v) is int for v in w) for w in ours["info"]["indx"])
        emb, real_emb = ours["language"]["emb"], real["language"]["emb"]
        assert emb.dtype == real_emb.dtype and emb.shape == (len(ours["info"]["indx"]), 1, 384)
        assert np.allclose(np.linalg.norm(emb[:, 0], axis=1), 1.0, atol=1e-5)
        assert all(isinstance(t, str) for t in ours["language"]["task"] + ours["language"]["ann"])
    ours = pickled(CALVIN_TINY / "validation" / "lang_annotations" / "embeddings.npy")
    real = pickled(sim_mini / "validation" / "lang_annotations" / "embeddings.npy")
    assert list(ours) == list(real)
    for task in real:
        assert ours[task]["ann"] == real[task]["ann"]  # the 34 validation sentences
        assert ours[task]["emb"].shape == real[task]["emb"].shape and ours[task]["emb"].dtype == np.float32


def test_statistics_and_hydra_config_match_sim_mini(sim_mini):
    for split in ("training", "validation"):
        ours = yaml.safe_load((CALVIN_TINY / split / "statistics.yaml").read_text())
        real = yaml.safe_load((sim_mini / split / "statistics.yaml").read_text())
        assert ours.keys() == real.keys()
        for key in ("robot_obs", "scene_obs"):
            assert ours[key][0].keys() == real[key][0].keys() and ours[key][0]["_target_"] == real[key][0]["_target_"]
            assert len(ours[key][0]["mean"]) == len(real[key][0]["mean"]) == len(ours[key][0]["std"])
        assert len(ours["act_min_bound"]) == 7 and ours["act_min_bound"][6] == -1.0 and ours["act_max_bound"][6] == 1.0
        cfg = yaml.safe_load((CALVIN_TINY / split / ".hydra" / "merged_config.yaml").read_text())
        real_cfg = yaml.safe_load((sim_mini / split / ".hydra" / "merged_config.yaml").read_text())
        assert cfg["cameras"] == real_cfg["cameras"]
        assert cfg["scene"]["surfaces"] == real_cfg["scene"]["surfaces"]
        assert list(cfg["scene"]["objects"]["movable_objects"]) == list(real_cfg["scene"]["objects"]["movable_objects"])
    info = pickled(CALVIN_TINY / "training" / "scene_info.npy")
    assert all(type(v) is list and all(type(x) is int for x in v) for v in info.values())


# -- content ---------------------------------------------------------------------------------------


def test_sizes_and_splits():
    info = pickled(CALVIN_TINY / "training" / "scene_info.npy")
    assert list(info) == ["calvin_scene_B", "calvin_scene_C", "calvin_scene_A"]  # the ABC split's order
    train_ids = np.load(CALVIN_TINY / "training" / "ep_start_end_ids.npy")
    assert len(train_ids) == 4 and train_ids[0, 0] == 0
    assert [info[s] for s in info] == [[0, int(train_ids[0, 1])], [int(train_ids[1, 0]), int(train_ids[1, 1])],
                                       [int(train_ids[2, 0]), int(train_ids[3, 1])]]
    n_train = int((train_ids[:, 1] - train_ids[:, 0] + 1).sum())
    val_ids = np.load(CALVIN_TINY / "validation" / "ep_start_end_ids.npy")
    n_val = int((val_ids[:, 1] - val_ids[:, 0] + 1).sum())
    assert 400 <= n_train <= 700 and 200 <= n_val <= 400
    assert val_ids[1, 0] > val_ids[0, 1] + 1  # ids jump, like the real validation split
    size = sum(p.stat().st_size for p in CALVIN_TINY.rglob("*") if p.is_file())
    assert size <= 8 * 2**20


def _training_sentences(facts: str) -> dict[str, set[str]]:
    section = facts[facts.index("### 3.1") : facts.index("### 3.2")]
    out: dict[str, set[str]] = {}
    task = None
    for line in section.splitlines():
        m = re.match(r"\*\*(\w+)\*\* \(\d+\)", line)
        if m:
            task = m.group(1)
            out[task] = set()
        elif task and line.startswith("- "):
            out[task].add(line[2:])
    return out


def test_windows_follow_calvin_annotator(shared_calvin):
    sentences = _training_sentences((shared_calvin / "FACTS.md").read_text())
    for split in ("training", "validation"):
        ann = pickled(CALVIN_TINY / split / "lang_annotations" / "auto_lang_ann.npy")
        windows, tasks, texts = ann["info"]["indx"], ann["language"]["task"], ann["language"]["ann"]
        ids = np.load(CALVIN_TINY / split / "ep_start_end_ids.npy")
        assert 12 <= len(windows) <= 20 and len(set(tasks)) >= 6
        for (s, e), task, text in zip(windows, tasks, texts):
            assert e == s + 64
            assert any(a <= s and e <= b for a, b in ids), (s, e)  # never crosses an episode boundary
            assert text in sentences[task]
        overlapping = sum(b[0] <= a[1] for a, b in zip(windows, windows[1:]))
        assert overlapping >= len(windows) // 2


def _block_pose(root, split, frame_id, frame, colour):
    return frame["scene_obs"][cs.block_slots(scene_of(root, split, frame_id))[colour]]


def test_labelled_tasks_happen_in_their_windows():
    """The state change each task names happens between the window's first and last frame (slots remapped)."""
    checks = {
        "move_slider_left": lambda a, b, c: b["scene_obs"][0] - a["scene_obs"][0] > 0.15,
        "move_slider_right": lambda a, b, c: b["scene_obs"][0] - a["scene_obs"][0] < -0.15,
        "open_drawer": lambda a, b, c: b["scene_obs"][1] - a["scene_obs"][1] > 0.12,
        "close_drawer": lambda a, b, c: b["scene_obs"][1] - a["scene_obs"][1] < -0.12,
        "turn_on_lightbulb": lambda a, b, c: (a["scene_obs"][4], b["scene_obs"][4]) == (0, 1),
        "turn_off_lightbulb": lambda a, b, c: (a["scene_obs"][4], b["scene_obs"][4]) == (1, 0),
        "turn_on_led": lambda a, b, c: (a["scene_obs"][5], b["scene_obs"][5]) == (0, 1),
        "turn_off_led": lambda a, b, c: (a["scene_obs"][5], b["scene_obs"][5]) == (1, 0),
    }
    seen = 0
    for split in ("training", "validation"):
        ann = pickled(CALVIN_TINY / split / "lang_annotations" / "auto_lang_ann.npy")
        for (s, e), task in zip(ann["info"]["indx"], ann["language"]["task"]):
            a, b = (np.load(CALVIN_TINY / split / f"episode_{i:07d}.npz") for i in (s, e))
            words = task.split("_")
            if task in checks:
                assert checks[task](a, b, None), (split, s, task)
            else:
                colour = words[1]
                pa, pb = _block_pose(CALVIN_TINY, split, s, a, colour), _block_pose(CALVIN_TINY, split, e, b, colour)
                others = [c for c in ("red", "blue", "pink") if c != colour]
                if words[0] == "lift":  # lifted somewhere in the window, the other blocks untouched
                    zs = [_block_pose(CALVIN_TINY, split, i, np.load(CALVIN_TINY / split / f"episode_{i:07d}.npz"), colour)[2]
                          for i in range(s, e + 1)]
                    assert max(zs) - pa[2] > 0.05, (split, s, task)
                elif words[0] == "push":
                    assert (pb[0] - pa[0]) * (1 if words[-1] == "right" else -1) > 0.1, (split, s, task)
                elif words[0] == "rotate":
                    turn = (pb[5] - pa[5] + np.pi) % (2 * np.pi) - np.pi
                    assert turn * (1 if words[-1] == "left" else -1) > np.radians(60), (split, s, task)
                for c in others:
                    assert np.allclose(_block_pose(CALVIN_TINY, split, s, a, c), _block_pose(CALVIN_TINY, split, e, b, c))
            seen += 1
    assert seen >= 24


def test_actions_follow_calvin_definitions():
    """actions[t] is frame t+1's tcp pose and gripper command; rel_actions is calvin_env's to_relative_action."""
    n = 0
    for split in ("training", "validation"):
        for frames in episodes(CALVIN_TINY / split):
            for f, nxt in zip(frames, frames[1:]):
                act, rel, robot = f["actions"], f["rel_actions"], f["robot_obs"]
                assert act.dtype == rel.dtype == robot.dtype == f["scene_obs"].dtype == np.float64
                assert np.allclose(act[:6], nxt["robot_obs"][:6]) and act[6] == nxt["robot_obs"][14]
                expect = np.concatenate([
                    np.clip(act[:3] - robot[:3], -0.02, 0.02) / 0.02,
                    np.clip((act[3:6] - robot[3:6] + np.pi) % (2 * np.pi) - np.pi, -0.05, 0.05) / 0.05,
                    [act[6]],
                ])
                assert np.allclose(rel, expect)
                assert np.all(np.abs(rel) <= 1) and rel[6] in (-1.0, 1.0)
                obs = f["scene_obs"]
                assert obs[4] == (1.0 if obs[3] > 0.044 else 0.0)  # the bulb follows the switch
                n += 1
    assert n > 600


def test_scenes_look_different():
    """Each scene's desk has FACTS 5.3's texture colour (lit from above), so scenes are told apart by their look."""
    desks = {s: np.asarray(cs.scene_colours(s)["desk"], dtype=float) for s in cs.SCENES}
    top_light = 0.6 + 0.4 * LIGHT[2]
    for split, frame_id in (("training", 0), ("training", 200), ("training", 400), ("validation", 0)):
        scene = scene_of(CALVIN_TINY, split, frame_id)
        with np.load(CALVIN_TINY / split / f"episode_{frame_id:07d}.npz") as z:
            image = z["rgb_static"]
        # a patch of free table top between the front edge and the blocks
        u, v = cs.project(np.array([0.3, -0.165, 0.44]), scene).astype(int)
        patch = image[v - 1 : v + 2, u - 1 : u + 2].reshape(-1, 3).astype(float)
        colour = np.median(patch, axis=0)
        nearest = min(desks, key=lambda s: np.abs(desks[s] * top_light - colour).sum())
        assert nearest == scene, (split, frame_id, colour)
