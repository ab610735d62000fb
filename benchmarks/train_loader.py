"""Training-loader throughput: the shard loader against per-frame npz loaders over the same (window, t) items.

    .venv/bin/python benchmarks/train_loader.py [--src CALVIN_ROOT] [--passes 3] [--subset lang]

Every loader produces what one training item needs: the observation at t (static + gripper images) and the
5-step rel_actions chunk t..t+4 (clipped at the window end). Baselines, read from the CALVIN source:
  npz-window   the way calvin_agent / RoboFlamingo-style loaders read a window: every frame file of the
               chunk is opened and its image and action keys are decompressed;
  npz-minimal  a best-case per-frame loader: images of frame t only, rel_actions of each chunk frame.
The shard loader is ShardExamples (images decoded once from memory-mapped Arrow, vectors read without
images), also measured with the processor step (`+ encode`, what a DataLoader worker does). All loaders run
in this process, passes interleaved, best pass kept, warm page cache; ratios are what to compare across machines.
"""

from __future__ import annotations

import argparse
import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402

from benchmarks.timing import best_each, write_report  # noqa: E402

CHUNK = 5


def items(shard, subset: str) -> list[tuple[int, int, int]]:
    """(t, last, n) for every item: observation frame, last in-window chunk frame."""
    out = []
    for n in range(shard.count(subset)):
        row, t = shard.locate(subset, n)
        end = int(shard._ends[subset][row])
        out.append((t, min(t + CHUNK - 1, end), n))
    return out


def npz_window(split: Path, work) -> None:
    for t, last, _ in work:
        acts, obs = [], None
        for f in range(t, last + 1):
            with np.load(split / f"episode_{f:07d}.npz") as z:
                frame = {k: z[k] for k in ("rgb_static", "rgb_gripper", "rel_actions")}
            acts.append(frame["rel_actions"])
            obs = obs or (frame["rgb_static"], frame["rgb_gripper"])
        np.stack(acts)


def npz_minimal(split: Path, work) -> None:
    for t, last, _ in work:
        with np.load(split / f"episode_{t:07d}.npz") as z:
            _ = z["rgb_static"], z["rgb_gripper"]
        acts = []
        for f in range(t, last + 1):
            with np.load(split / f"episode_{f:07d}.npz") as z:
                acts.append(z["rel_actions"])
        np.stack(acts)


def shard_loader(shard, subset: str, work, encode=None) -> None:
    for _, _, n in work:
        ex = shard.example(subset, n)
        if encode is not None:
            encode(ex)


def best_rates(loaders: dict, n_items: int, passes: int) -> dict[str, float]:
    """Each loader's best pass (samples/s); passes are interleaved so that a noisy neighbour hits all alike."""
    for fn in loaders.values():
        fn()  # warm-up: page cache, lazy opens
    return {name: n_items / t for name, t in best_each(loaders, passes).items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--src", type=Path, default=ROOT.parent / "shared" / "calvin_sim_mini")
    ap.add_argument("--shards", type=Path, default=None, help="existing shard root (default: convert --src)")
    ap.add_argument("--subset", default="lang")
    ap.add_argument("--passes", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "train_loader.json")
    args = ap.parse_args()

    import torch

    from oe_train import model as models
    from oe_train.action_tokenizer import ActionTokenizer
    from oe_train.data import ShardExamples
    from oe_train.prepare import split_roots
    from oe_train.prompt import Encoder

    torch.set_num_threads(1)
    if args.shards is None:
        from oe_data.config import ConvertConfig
        from oe_data.convert import convert

        tmp = Path(tempfile.mkdtemp(prefix="bench-shards-"))
        atexit.register(shutil.rmtree, tmp, True)
        args.shards = tmp / "shards"
        convert(args.src / "training", args.shards, ConvertConfig(subsets=(args.subset,), fractions={args.subset: 1.0}))
    else:
        args.shards = split_roots(args.shards)[0]
    shard = ShardExamples(args.shards, [args.subset], ActionTokenizer.unit(list(range(512, 768))))
    work = items(shard, args.subset)
    split = args.src / "training"
    encoder = Encoder(models.load("tiny").processor)
    n = len(work)
    results = best_rates({
        "npz-window": lambda: npz_window(split, work),
        "npz-minimal": lambda: npz_minimal(split, work),
        "shards": lambda: shard_loader(shard, args.subset, work),
        "shards + encode": lambda: shard_loader(shard, args.subset, work, encoder.encode),
    }, n, args.passes)
    report = {"items": n, "subset": args.subset, "passes": args.passes, "samples_per_s": results,
              "speedup_vs_npz_window": results["shards"] / results["npz-window"],
              "speedup_vs_npz_minimal": results["shards"] / results["npz-minimal"],
              "image_codec": shard.ds.manifest["config"]["image_codec"], "cpu_count": os.cpu_count()}
    print(f"{n} items of '{args.subset}', best of {args.passes} interleaved passes (single process, warm cache)")
    for name, r in results.items():
        print(f"  {name:16s} {r:9.1f} samples/s")
    print(f"  shards vs npz-window: {report['speedup_vs_npz_window']:.1f}x, vs npz-minimal: "
          f"{report['speedup_vs_npz_minimal']:.1f}x")
    write_report(args.out, report)


if __name__ == "__main__":
    main()
