"""Training steps/s of the tiny model on CPU: model compute alone, and the whole loop (loader + encode + step).

    .venv/bin/python benchmarks/train_steps.py [--src CALVIN_ROOT] [--batch-size 8] [--steps 30] [--threads 1]

`model`: forward + backward + AdamW on pre-encoded batches drawn like training (all subsets mixed).
`loop`: oe_train.loop.train end to end (num_workers 0 and 2), steps/s from its own timing (first steps dropped).
"""

from __future__ import annotations

import argparse
import atexit
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from benchmarks.timing import write_report  # noqa: E402


def _args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--src", type=Path, default=ROOT.parent / "shared" / "calvin_sim_mini")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest for the tiny model)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "train_steps.json")
    return ap.parse_args()


def _model_rate(shards: Path, batch_size: int, steps: int) -> dict:
    """Forward + backward + AdamW alone on pre-encoded batches drawn like training: steps/s, tokens, params."""
    import numpy as np
    import torch

    import oe_train.model as models
    from oe_train.action_tokenizer import ActionTokenizer
    from oe_train.data import ShardExamples
    from oe_train.prompt import Encoder, collate
    from oe_train.sampling import MixStream

    loaded = models.load("tiny")
    shard = ShardExamples(shards, None, ActionTokenizer.unit(models.action_token_ids(loaded)))
    enc = Encoder(loaded.processor)
    stream = MixStream(shard.counts(), {s: 1.0 for s in shard.subsets}, seed=0)
    draws = list(stream.draws(0, batch_size * (steps + 3)))
    batches = [collate([enc.encode(shard.example(s, i)) for s, i in draws[k:k + batch_size]],
                       enc.tokenizer.pad_token_id) for k in range(0, len(draws), batch_size)]
    model = loaded.model.train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    times = []
    for batch in batches:
        t = time.perf_counter()
        model(**batch).loss.backward()
        opt.step()
        opt.zero_grad()
        times.append(time.perf_counter() - t)
    return {"steps_per_s": 1.0 / float(np.median(times[3:])), "subsets": shard.subsets,
            "tokens": float(np.mean([b["attention_mask"].sum() for b in batches])),
            "params": sum(p.numel() for p in model.parameters())}


def _loop_rates(shards: Path, tmp: Path, batch_size: int, steps: int) -> dict[str, float]:
    """oe_train.loop.train end to end with 0 and 2 loader workers: steps/s from its own step times."""
    import numpy as np

    from oe_train.config import TrainConfig
    from oe_train.loop import train

    loop = {}
    for workers in (0, 2):
        stamps: list[float] = []
        train(TrainConfig(shards=str(shards), out=str(tmp / f"run-{workers}"), max_steps=steps, batch_size=batch_size,
                          num_workers=workers, log_every=steps, save_every=10 ** 6, eval_items=0),
              on_step=lambda info: stamps.append(time.perf_counter()))
        loop[f"workers={workers}"] = 1.0 / float(np.median(np.diff(stamps[3:])))
    return loop


def main() -> None:
    args = _args()
    import torch

    from oe_data.config import SUBSETS, ConvertConfig
    from oe_data.convert import convert

    torch.set_num_threads(args.threads)
    tmp = Path(tempfile.mkdtemp(prefix="bench-steps-"))
    atexit.register(shutil.rmtree, tmp, True)
    shards = tmp / "shards"
    convert(args.src / "training", shards, ConvertConfig(fractions={s: 1.0 for s in SUBSETS}))
    m = _model_rate(shards, args.batch_size, args.steps)
    model_steps = m["steps_per_s"]
    loop = _loop_rates(shards, tmp, args.batch_size, args.steps)
    report = {"batch_size": args.batch_size, "threads": args.threads, "subsets": m["subsets"],
              "mean_tokens_per_sample": m["tokens"] / args.batch_size,
              "model_steps_per_s": model_steps, "model_samples_per_s": model_steps * args.batch_size,
              "loop_steps_per_s": loop, "params": m["params"], "cpu_count": os.cpu_count()}
    print(f"tiny model ({report['params']:,} params), batch {args.batch_size}, {args.threads} thread(s), "
          f"{report['mean_tokens_per_sample']:.0f} tokens/sample, subsets {', '.join(m['subsets'])}")
    print(f"  model only : {model_steps:6.2f} steps/s ({model_steps * args.batch_size:.0f} samples/s)")
    for name, r in loop.items():
        print(f"  loop {name:10s}: {r:6.2f} steps/s ({r * args.batch_size:.0f} samples/s)")
    write_report(args.out, report)

if __name__ == "__main__":
    main()
