"""Detector throughput on real CALVIN renders: scene-state, the tiny OWLv2 / Grounding DINO, and a whole object bank.

    .venv/bin/python benchmarks/detectors.py [--src ../shared/calvin_sim_mini/training] [--frames 64] [--device cpu]

The tiny models are random (hidden size 32, 64 px input): their frames/s measures the code path (batching,
pre/post-processing, our best-box-per-object selection), not what real OWLv2 weights would cost at 960 px.
Frames are decoded once beforehand, so the numbers are detector time only.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.timing import best  # noqa: E402
from oe_data.config import ConvertConfig  # noqa: E402
from oe_data.detect.base import FrameContext  # noqa: E402
from oe_data.detect.registry import make_detector  # noqa: E402
from oe_data.objects.bank import build_bank  # noqa: E402
from oe_data.sources.calvin import CalvinSplit  # noqa: E402
from oe_data.subsets.phrases import load_vocabulary  # noqa: E402


def load_frames(split: CalvinSplit, n: int):
    ids = [split.episodes[0].start + i for i in range(min(n, split.num_frames))]
    arrays = [split.read(f, ("rgb_static", "scene_obs", "robot_obs")) for f in ids]
    images = [a["rgb_static"] for a in arrays]
    contexts = [FrameContext(f, split.scene_of(f), a["scene_obs"], a["robot_obs"]) for f, a in zip(ids, arrays)]
    return images, contexts


def fps(detector, images, contexts, objects, repeat: int = 3) -> float:
    detector.detect(images[:2], objects, contexts[:2])  # warm-up (lazy init, allocator)
    return len(images) / best(lambda: detector.detect(images, objects, contexts), repeat)


def tiny(name: str, device: str, tmp: Path):
    from oe_data.detect import grounding_dino, owlv2

    module = {"owlv2": owlv2, "grounding-dino": grounding_dino}[name]
    model, processor = module.tiny_parts()
    path = tmp / name
    model.save_pretrained(path)
    processor.save_pretrained(path)
    det = make_detector(name, str(path), device=device)
    det.threshold = 0.0
    return det


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--src", type=Path, default=ROOT.parent / "shared" / "calvin_sim_mini" / "training")
    parser.add_argument("--frames", type=int, default=64)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()

    split = CalvinSplit(args.src)
    images, contexts = load_frames(split, args.frames)
    objects = load_vocabulary().objects
    result = {"frames": len(images), "objects": len(objects), "device": args.device}
    result["scene_state_fps"] = round(fps(make_detector("scene-state"), images, contexts, objects), 1)
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("owlv2", "grounding-dino"):
            det = tiny(name, args.device, Path(tmp))
            result[f"tiny_{name.replace('-', '_')}_fps"] = round(fps(det, images, contexts, objects), 1)
        t = time.perf_counter()
        files = build_bank(split, Path(tmp) / "bank", ConvertConfig(subsets=("vos",)))
        entry = next(iter(files.values()))
        result["bank_scene_state_s"] = round(time.perf_counter() - t, 2)
        result["bank_frames"] = ConvertConfig().objects_per_scene * len(split.scenes)
        result["bank_crops"] = entry["rows"]
        result["bank_filtered"] = entry["filtered"]
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
