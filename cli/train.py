"""oe-train: train an OE-VLA model on oe-data shards; plot its loss curves; report offline metrics.

    oe-train SHARDS --out RUN [options]     train (SHARDS: a shard set, or a root with training/ + validation/)
    oe-train plot RUN                       loss curves -> RUN/loss.png
    oe-train eval RUN SHARDS                offline metrics -> JSON

Multi-GPU: `accelerate launch -m cli.train SHARDS --out RUN ...` or `torchrun --nproc-per-node N -m cli.train ...`.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Callable, List, Optional

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from cli.common import console, guarded, make_app
from cli.options import Opt, Values, from_dataclasses
from oe_train.config import FAMILY_DEFAULTS, FamilyDefaults, TrainConfig

SUBCOMMANDS = ("plot", "eval")
EPILOG = ("Other commands: 'oe-train plot RUN' (loss curves to PNG) and 'oe-train eval RUN SHARDS' (offline metrics "
          "to JSON); see 'oe-train plot --help', 'oe-train eval --help'. Multi-GPU: 'accelerate launch -m cli.train "
          "SHARDS --out RUN' or 'torchrun --nproc-per-node N -m cli.train SHARDS --out RUN'.")

train_app = make_app()
tools_app = make_app("Inspect a training run.")


def _family(what: Callable[[FamilyDefaults], str]) -> Callable[[object], str]:
    """--help's default of a field that a model family fills in (oe_train.config.FAMILY_DEFAULTS)."""
    return lambda _: f"{what(FAMILY_DEFAULTS['scratch'])} from scratch, {what(FAMILY_DEFAULTS['finetune'])} fine-tuning"


def _length(d: FamilyDefaults) -> str:
    return f"{d.max_steps} steps" if d.max_steps is not None else f"{d.epochs:g} epoch" + "s" * (d.epochs != 1)


def _warmup(d: FamilyDefaults) -> str:
    return f"{d.warmup:g} steps" if d.warmup >= 1 else f"{d.warmup:.0%} of the run"


# How the TrainConfig fields differ on the command line from their names, types and defaults.
TRAIN_OPTIONS = {
    "shards": Opt(argument=True, type=Path),
    "out": Opt(flags=("--out", "-o"), type=Path),
    "init": Opt(type=Optional[Path]),
    "max_steps": Opt(show=_family(_length)),
    "lr": Opt(show=_family(lambda d: f"{d.lr:g}")),
    "warmup_steps": Opt(show=_family(_warmup)),
    "grounding_json": Opt(type=Optional[List[Path]], parse=lambda paths, default: list(paths) or default,
                          note="Repeatable."),
    "image_root": Opt(type=Optional[Path]),
}


@train_app.command(epilog=EPILOG)
@from_dataclasses(TrainConfig, options=TRAIN_OPTIONS)
def train(values: Values = None, debug: bool = typer.Option(False, help="Show tracebacks.")) -> None:
    """Train an OE-VLA model on SHARDS (written by `oe-data convert`) into the run directory --out."""
    from oe_train.loop import train as run_train

    def go():
        cfg = values.build(TrainConfig)
        with _progress() as on_step:
            return run_train(cfg, on_step)

    result = guarded(go, debug)
    for note in result.notes:
        typer.echo(f"note: {note}", err=True)
    last = f", loss {result.losses[-1]:.4f}" if result.losses else ""
    typer.echo(f"{result.run}: step {result.step}{last}")
    if result.eval:
        _print_report(result.eval, "validation")
        typer.echo(str(result.run / "eval.json"))


def _metrics(r: dict) -> str:
    gripper = "" if r["gripper_acc"] is None else f", gripper {r['gripper_acc']:.3f}"
    return f"acc {r['action_token_acc']:.3f}, L1 {r['l1']:.4f}{gripper}"


def _verdict(r: dict) -> str:
    if "beats_baseline" not in r:
        return ""
    if r["beats_baseline"]:
        return " -> beats the baselines"
    lost = ", ".join(k for k, ok in r["beats"].items() if not ok)
    return f" -> does NOT beat the baselines ({lost})"


def _print_report(report: dict, title: str) -> None:
    """Model metrics beside the baselines, overall and per subset, each with its verdict."""
    o = report["overall"]
    typer.echo(f"{title} ({o['items']} items, teacher forced): model {_metrics(o)}{_verdict(o)}")
    for name, b in o.get("baselines", {}).items():
        typer.echo(f"  baseline {name}: {_metrics(b)}")
    for subset, r in report["subsets"].items():
        typer.echo(f"  {subset} ({r['items']} items): model {_metrics(r)}{_verdict(r)}")
        for name, b in r.get("baselines", {}).items():
            typer.echo(f"    baseline {name}: {_metrics(b)}")


class _bar:
    """A rich progress bar for a (done, total) callback."""

    def __init__(self, label: str, unit: str):
        self.label, self.unit = label, unit

    def __enter__(self):
        self.bar = Progress(TextColumn(f"[bold]{self.label}"), BarColumn(), MofNCompleteColumn(),
                            TextColumn(self.unit), TimeRemainingColumn(), console=console,
                            disable=not console.is_terminal and os.environ.get("OE_PROGRESS") != "1")
        self.bar.__enter__()
        self.task = None
        return self.update

    def update(self, done: int, total: int) -> None:
        if self.task is None:
            self.task = self.bar.add_task(self.label, total=total)
        self.bar.update(self.task, completed=done)

    def __exit__(self, *exc):
        return self.bar.__exit__(*exc)


class _progress:
    """A rich progress bar fed by the loop's per-step hook (loss and samples/s)."""

    def __enter__(self):
        self.bar = Progress(TextColumn("[bold]train"), BarColumn(), MofNCompleteColumn(),
                            TextColumn("loss {task.fields[loss]:.4f}"), TextColumn("{task.fields[rate]:.1f} samples/s"),
                            TimeRemainingColumn(), console=console,
                            disable=not console.is_terminal and os.environ.get("OE_PROGRESS") != "1")
        self.bar.__enter__()
        self.task = None
        return self.update

    def update(self, info: dict) -> None:
        if self.task is None:
            self.task = self.bar.add_task("train", total=info["max_steps"], completed=info["step"] - 1, loss=0.0, rate=0.0)
        self.bar.update(self.task, completed=info["step"], loss=info["loss"], rate=info["samples_per_s"])

    def __exit__(self, *exc):
        return self.bar.__exit__(*exc)


@tools_app.command()
def plot(
    run: Path = typer.Argument(..., help="A run directory (reads RUN/metrics.jsonl)."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="PNG path (default RUN/loss.png)."),
    debug: bool = typer.Option(False, help="Show tracebacks."),
) -> None:
    """Draw the run's loss and accuracy curves (train per logged step, validation points) to a PNG."""
    from oe_train.plot import plot_run

    typer.echo(str(guarded(lambda: plot_run(run, out), debug)))


@tools_app.command("eval")
def eval_(
    run: Path = typer.Argument(..., help="A run directory (its newest checkpoint) or a checkpoint directory."),
    shards: Path = typer.Argument(..., help="A shard set, or a root (its validation/ shard set is used)."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="JSON path (default RUN/eval-<shards>.json)."),
    items: int = typer.Option(64, help="Items per subset, spread evenly over each subset."),
    batch_size: int = typer.Option(8, help="Batch size of the forward passes."),
    subsets: Optional[str] = typer.Option(None, help="Comma-separated subsets (default: those the run trained on)."),
    debug: bool = typer.Option(False, help="Show tracebacks."),
) -> None:
    """Offline metrics (teacher forced): action-token accuracy, per-dimension L1, gripper accuracy, per subset and task."""
    from oe_train.evaluate import evaluate_run

    chosen = [s.strip() for s in subsets.split(",") if s.strip()] if subsets else None
    target = out or (run / f"eval-{shards.resolve().name}.json" if run.is_dir() else Path(f"eval-{shards.name}.json"))

    def go() -> dict:
        from oe_data.shards.files import atomic

        with _bar("eval", "items") as tick:
            report = evaluate_run(run, shards, items, batch_size, chosen, progress=tick)
        with atomic(target) as tmp:
            tmp.write_text(json.dumps(report, indent=1, sort_keys=True) + "\n")
        return report

    _print_report(guarded(go, debug), "offline metrics")
    typer.echo(str(target))


def main(argv: list[str] | None = None) -> None:
    """Console entry point: `oe-train plot|eval ...` go to the tools, anything else trains."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in SUBCOMMANDS:
        tools_app(args=argv, prog_name="oe-train")
    else:
        train_app(args=argv, prog_name="oe-train")


if __name__ == "__main__":
    main()
