"""The run directory: its layout, checkpoint writing (atomic rename) and finding the checkpoint to load."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from oe_data.errors import ConfigError
from oe_data.shards import files
from oe_data.shards.files import TMP_SUFFIX

RUN_JSON = "run.json"  # config, stage, shard fingerprint: written when the run starts
METRICS = "metrics.jsonl"  # one JSON object per logged step / evaluation
CHECKPOINTS = "checkpoints"
EVAL_JSON = "eval.json"
PLOT = "loss.png"
ACTION_TOKENIZER = "action_tokenizer.json"
TRAINER_STATE = "trainer_state.json"  # step, fingerprint, sample options, prompt format, draws consumed
OPTIMIZER = "optimizer.pt"
SCHEDULER = "scheduler.pt"
RNG = "rng.pt"


def checkpoint_dir(run: Path, step: int) -> Path:
    return Path(run) / CHECKPOINTS / f"step-{step:07d}"


def checkpoints(run: Path) -> list[Path]:
    """Complete checkpoints of a run, oldest first (a .tmp folder is an interrupted save)."""
    root = Path(run) / CHECKPOINTS
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if p.is_dir() and p.name.startswith("step-") and not p.name.endswith(TMP_SUFFIX)
                  and (p / TRAINER_STATE).is_file())


def latest(run: Path) -> Path | None:
    found = checkpoints(run)
    return found[-1] if found else None


def resolve(path: str | Path) -> Path:
    """A checkpoint directory, or a run directory (its newest checkpoint)."""
    path = Path(path)
    if (path / TRAINER_STATE).is_file():
        return path
    if not path.exists():
        raise ConfigError("run or checkpoint directory does not exist", path)
    found = latest(path)
    if found is None:
        raise ConfigError("holds no checkpoint (no checkpoints/step-*/trainer_state.json)", path)
    return found


def prune(run: Path, keep: int) -> None:
    for old in checkpoints(run)[:-keep]:
        shutil.rmtree(old)
    for stale in (Path(run) / CHECKPOINTS).glob(f"*{TMP_SUFFIX}"):
        shutil.rmtree(stale)


def read_state(ckpt: Path) -> dict:
    return json.loads((Path(ckpt) / TRAINER_STATE).read_text())


def read_metrics(run: Path) -> list[dict]:
    path = Path(run) / METRICS
    if not path.is_file():
        raise ConfigError(f"has no {METRICS}", run)
    rows = []
    for n, line in enumerate(path.read_text().splitlines()):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except ValueError:
                raise ConfigError("line is not JSON (a run killed while logging?)", path, n + 1) from None
    return rows


def truncate_metrics(run: Path, step: int) -> None:
    """Drop training lines logged after `step` (a resumed run logs them again), and a line torn by a crash."""
    path = Path(run) / METRICS
    if not path.is_file():
        return
    kept = [line for line in path.read_text().splitlines() if line.strip() and _step_of(line) <= step]
    files.write_text(path, "".join(line + "\n" for line in kept))


def _step_of(line: str) -> float:
    # Metrics lines are flushed before the checkpoint of their step is saved, so a torn line is always past it.
    try:
        return json.loads(line).get("step", 0)
    except ValueError:
        return float("inf")
