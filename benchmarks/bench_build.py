"""Build time of OE-CALVIN suites: 300 sequences x 5 subsets, base and hard, with a per-subset breakdown.

    .venv/bin/python benchmarks/bench_build.py [--src ../shared/calvin_sim_mini] [--num-sequences 300] [--workers 1]

Simulator work (calvin_env renders, oracle checks, env builds, VDL replays, VOS renders) is reported apart
under "simulator_s" (run with --workers 1: work in worker processes is not clocked; replays run in a child).

calvin_sim_mini has demos for only 8 of the 34 tasks, so most VGR/VDL subtasks there fall back to text and
cost nothing. The benchmark therefore also builds from a "full-coverage" copy of the same source: the same
real frame files (symlinked), with the annotated windows relabelled so that every task has windows in scene D
(validation) and in scenes A/B/C (training). That is the work a real CALVIN dataset asks for.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from oe_bench import kit as kit_module  # noqa: E402
from oe_bench import sim_render  # noqa: E402
from oe_bench.build import BuildConfig, build_suite  # noqa: E402
from oe_bench.sequences import get_sequences  # noqa: E402
from oe_bench.tasks import EVAL_SENTENCES, TASK_NAMES  # noqa: E402

WINDOW = 48  # frames per relabelled window (the real ones are 64; sim_mini episodes are short)
STRIDE = 4


def full_coverage_copy(src: Path, dst: Path) -> Path:
    """A CALVIN root with src's frames (symlinks) and windows relabelled round-robin over all 34 tasks."""
    for split in ("training", "validation"):
        s, d = src / split, dst / split
        (d / "lang_annotations").mkdir(parents=True)
        for f in s.glob("episode_*.npz"):
            (d / f.name).symlink_to(f.resolve())
        for name in ("ep_start_end_ids.npy", "ep_lens.npy", "scene_info.npy", "statistics.yaml"):
            if (s / name).exists():
                shutil.copy(s / name, d / name)
        if (s / ".hydra").is_dir():  # calvin_env is built from it
            shutil.copytree(s / ".hydra", d / ".hydra")
        indx, tasks = [], []
        for start, end in np.load(s / "ep_start_end_ids.npy").tolist():
            for a in range(start, end - WINDOW + 1, STRIDE):
                indx.append((a, a + WINDOW))
                tasks.append(TASK_NAMES[len(tasks) % len(TASK_NAMES)])
        ann = {"info": {"indx": indx, "episodes": []},
               "language": {"ann": [EVAL_SENTENCES[t] for t in tasks], "task": tasks,
                            "emb": np.zeros((len(indx), 1, 384), np.float32)}}
        np.save(d / "lang_annotations" / "auto_lang_ann.npy", ann, allow_pickle=True)
    return dst


SIM_TIME: dict[str, float] = {}


def _clocked(owner, name: str, key: str) -> None:
    """Wrap owner.name so that its wall time adds up under SIM_TIME[key] (simulator work, measured apart)."""
    inner = getattr(owner, name)

    def wrapper(*args, **kwargs):
        t = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            SIM_TIME[key] = SIM_TIME.get(key, 0.0) + time.perf_counter() - t

    setattr(owner, name, wrapper)


# Rendering and oracle checks in calvin_env (in this process: run with --workers 1 to see all of it).
_clocked(sim_render.SimRenderer, "render", "render_s")
_clocked(sim_render.SimRenderer, "info", "oracle_info_s")
_clocked(sim_render.SimRenderer, "_build", "env_build_s")
_clocked(kit_module, "replay_fresh", "vdl_replay_s")
_clocked(kit_module, "render_pool", "vos_render_s")


def _cpu() -> float:
    """CPU seconds of this process and its finished children (worker processes): less noisy than wall time."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def timed_build(src: Path, out: Path, config: BuildConfig, workers: int) -> dict:
    marks: dict[str, float] = {}
    t0 = time.perf_counter()

    def progress(event: str, name: str, advance: int, total: int) -> None:
        if event == "done":
            marks[name] = time.perf_counter()

    shutil.rmtree(out, ignore_errors=True)
    SIM_TIME.clear()
    cpu0 = _cpu()
    manifest = build_suite(src, out, config, progress, workers=workers)
    total = time.perf_counter() - t0
    cpu = _cpu() - cpu0
    prepared = max([marks[k] for k in ("object images", "demo replays") if k in marks], default=t0)
    prev, per_type = prepared, {}
    for t in config.subsets:
        per_type[t] = round(marks[t] - prev, 2)
        prev = marks[t]
    size = sum(f["bytes"] for f in manifest["files"])
    return {"seconds": round(total, 2), "cpu_s": round(cpu, 2), "load_1min": round(os.getloadavg()[0], 2),
            "prepare_s": round(prepared - t0, 2),
            "per_type_s": per_type, "mb": round(size / 1e6, 1), "fallbacks": len(manifest["fallbacks"]),
            "simulator_s": {k: round(v, 2) for k, v in sorted(SIM_TIME.items())},
            "composed_goals": sum(v for k, v in manifest["assets"]["tallies"].get("vgr_goals", {}).items()
                                  if k.startswith("composed")),
            "vdl_replays": manifest["assets"]["tallies"].get("vdl_replays", {})}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--src", type=Path, default=ROOT.parent / "shared" / "calvin_sim_mini")
    ap.add_argument("--num-sequences", type=int, default=300)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--levels", default="base,hard")
    ap.add_argument("--sources", default="sim_mini,full_coverage", help="sim_mini (as is) and/or full_coverage")
    args = ap.parse_args()

    t = time.perf_counter()
    get_sequences(1000)
    results = {"get_sequences_1000_s": round(time.perf_counter() - t, 2), "builds": []}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        full = full_coverage_copy(args.src, tmp / "full")
        sources = {"sim_mini": args.src, "full_coverage": full}
        for source_name in args.sources.split(","):
            src = sources[source_name]
            for level in args.levels.split(","):
                config = BuildConfig(level=level, num_sequences=args.num_sequences, allow_fallback=True)
                r = timed_build(src, tmp / f"suite-{source_name}-{level}", config, args.workers)
                r.update(source=source_name, level=level, workers=args.workers,
                         sequences_x_types=f"{args.num_sequences}x{len(config.subsets)}")
                results["builds"].append(r)
                print(json.dumps(r), flush=True)
    print(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
