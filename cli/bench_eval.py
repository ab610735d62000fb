"""`oe-bench eval`: roll a policy out on an OE-CALVIN suite and write the paper's tables; `oe-bench serve-policy`.

Registered by cli/bench.py as `app.command("eval")(eval_command)` and
`app.command("serve-policy")(serve_policy_command)`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from cli.common import console, guarded, renamed, split_list
from cli.options import Opt, Values, from_dataclasses
from oe_bench.evaluate.runner import EvalConfig, RunOptions


def _subsets(text: Optional[str]) -> Optional[tuple[str, ...]]:
    return split_list(text or "") or None  # None: every subset of the suite


def _lh(rates) -> str:
    return " ".join("–" if r != r else f"{100 * r:.0f}" for r in rates)


class _Bars:
    """One bar per subset, its label showing the running LH-1..LH-5 (%)."""

    def __init__(self):
        self.bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                            TimeRemainingColumn(), console=console,
                            disable=not console.is_terminal and os.environ.get("OE_PROGRESS") != "1")
        self.tasks: dict[str, int] = {}

    def __call__(self, event: str, data: dict) -> None:
        if event == "plan":
            self.bar.start()
            for t, total in data["totals"].items():
                self.tasks[t] = self.bar.add_task(self._label(t, data["lh"][t]), total=total, completed=data["done"][t])
            if data["todo"] == 0:
                console.print("every selected sequence is already in the log; writing the report")
        elif event == "estimate":
            console.print(f"estimate: {data['text']}")
        elif event == "sequence":
            t = data["subset"]
            self.bar.update(self.tasks[t], completed=data["done"], description=self._label(t, data["lh"]))
        elif event == "done":
            self.bar.stop()

    @staticmethod
    def _label(subset: str, lh) -> str:
        return f"{subset:<5} LH-1..5 % {_lh(lh)}"


# How the EvalConfig and RunOptions fields differ on the command line from their names, types and defaults.
EVAL_OPTIONS = {
    "suite": Opt(argument=True, type=Path),
    "policy": Opt(flags=("--policy",)),
    "out": Opt(flags=("--out", "-o"), type=Path),
    # --types is the deprecated name of --subsets (hidden, for old scripts).
    "subsets": Opt(flags=("--subsets",), type=Optional[str], parse=lambda text, _: _subsets(text)),
    "render_every_step": Opt(flags=("--render-every-step",)),
    "dataset": Opt(type=Optional[Path]),
    "serve_policy": Opt(flags=("--serve-policy/--no-serve-policy",)),
    "run": Opt(hidden=True),  # its fields are options of their own (RunOptions)
}


@from_dataclasses(EvalConfig, RunOptions, options=EVAL_OPTIONS)
def eval_command(values: Values = None,
                 deprecated_types: Optional[str] = typer.Option(None, "--types", hidden=True,
                                                                help="Deprecated name of --subsets."),
                 debug: bool = typer.Option(False, help="Show tracebacks.")) -> None:
    """Roll POLICY out on SUITE with CALVIN's protocol and write the LH-1..LH-5 / Avg. Len report."""
    from oe_bench.evaluate.runner import evaluate

    def go():
        extra = {}
        if deprecated_types is not None:
            extra["subsets"] = _subsets(renamed(values.raw.get("subsets"), deprecated_types, "--subsets", "--types"))
        config = values.build(EvalConfig, run=values.build(RunOptions), **extra)
        bars = _Bars()
        try:
            return evaluate(config, bars)
        finally:
            bars.bar.stop()

    report = guarded(go, debug)
    out = values.raw["out"]
    render_used = report.get("env", {}).get("render")
    if report.get("env", {}).get("warning"):
        console.print(f"rendering: {render_used}. {report['env']['warning']}.")
    typer.echo((Path(out) / "results.md").read_text(), nl=False)
    typer.echo(f"-> {Path(out) / 'results.json'}, {Path(out) / 'results.png'}")


def serve_policy_command(
    run: Path = typer.Argument(..., help="A trained run (or checkpoint) directory."),
    host: str = typer.Option("127.0.0.1", help="Interface to listen on (0.0.0.0 for other machines)."),
    port: int = typer.Option(8765, help="TCP port."),
    device: Optional[str] = typer.Option(None, help="Torch device (default: cuda if present)."),
    max_batch: int = typer.Option(32, help="Largest batch of concurrent act calls."),
    debug: bool = typer.Option(False, help="Show tracebacks."),
) -> None:
    """Serve a trained OE-VLA run over the oe-vla policy protocol (batched), for `oe-bench eval --policy http://...`."""
    from oe_bench.evaluate.policy import RunDirFactory
    from oe_bench.evaluate.protocol import PolicyServer

    server = guarded(lambda: PolicyServer(RunDirFactory(str(run), device)(), host, port, max_batch), debug)
    console.print(f"serving {run} at {server.url} (batching: {server.batched}); Ctrl-C stops")
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        server.close()
