"""Cost of training-time VOS object draws: building VOS items with a crop drawn per example vs the conversion's crop.

    .venv/bin/python benchmarks/train_draws.py [--src CALVIN_SPLIT] [--passes 3]

Both loaders are ShardExamples over the same vos items of one shard set (converted here from --src, default
the committed fixture's training split); `fixed` decodes the stored crop, `draw` looks the mention up in the
bank and decodes a crop drawn with (seed, draw number, position). Same process, passes interleaved, best pass
kept: the ratio draw / fixed is what to compare across machines.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from benchmarks.timing import best_each, write_report  # noqa: E402


def main() -> None:
    from oe_data.config import ConvertConfig
    from oe_data.convert import convert
    from oe_train.action_tokenizer import ActionTokenizer
    from oe_train.data import ObjectDraws, ShardExamples

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--src", type=Path, default=ROOT / "fixtures" / "calvin_tiny" / "training")
    parser.add_argument("--passes", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "train_draws.json")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        shards = Path(tmp) / "shards"
        convert(args.src, shards, ConvertConfig(subsets=("vos",), fractions={"vos": 1.0}))
        tok = ActionTokenizer.unit(list(range(256)))
        loaders = {"fixed": ShardExamples(shards, ["vos"], tok),
                   "draw": ShardExamples(shards, ["vos"], tok, draws=ObjectDraws(seed=0))}
        n = loaders["fixed"].count("vos")

        def every_item(loader):
            def run():
                for item in range(n):
                    loader.example("vos", item, item)
            return run

        best = best_each({name: every_item(loader) for name, loader in loaders.items()}, args.passes)
    report = {"items": n, "fixed_items_per_s": n / best["fixed"], "draw_items_per_s": n / best["draw"],
              "draw_over_fixed_time": best["draw"] / best["fixed"]}
    print(f"{n} vos items: fixed {report['fixed_items_per_s']:.0f}/s, draw {report['draw_items_per_s']:.0f}/s, "
          f"draw / fixed time {report['draw_over_fixed_time']:.2f}")
    write_report(args.out, report)


if __name__ == "__main__":
    main()
