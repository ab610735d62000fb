"""oe-bench: build the OE-CALVIN base / hard suites, inspect them, draw a sequence, evaluate a policy."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from cli.bench_eval import eval_command, serve_policy_command
from cli.common import guarded, make_app, out_console, progress_bar, renamed, split_list
from cli.options import Opt, Values, from_dataclasses
from oe_bench.build_config import IMAGE_CODECS, BuildConfig
from oe_bench.suite import SUBSETS

app = make_app("OE-CALVIN: CALVIN's evaluation chains with open-ended multimodal instructions (base and hard suites).")


# How the BuildConfig fields differ on the command line from their names, types and defaults.
BUILD_OPTIONS = {
    "subsets": Opt(type=str, parse=lambda text, _: split_list(text), show=",".join,
                   note="Comma-separated, from: " + ", ".join(SUBSETS) + "."),
    "object_images": Opt(type=Optional[Path]),
    "image_codec": Opt(note="One of: " + ", ".join(IMAGE_CODECS) + "."),
}


@app.command()
@from_dataclasses(BuildConfig, options=BUILD_OPTIONS)
def build(
    src: Path = typer.Argument(..., help="CALVIN dataset root holding validation/ (scene D) and, for hard, training/."),
    out: Path = typer.Option(..., "--out", "-o", help="Suite folder to write (manifest.json + sequences/<subset>.arrow)."),
    values: Values = None,
    types: Optional[str] = typer.Option(None, "--types", hidden=True, help="Deprecated name of --subsets."),
    workers: int = typer.Option(1, help="Processes rendering rows (the output does not depend on it)."),
    overwrite: bool = typer.Option(False, help="Replace a suite already in OUT."),
    debug: bool = typer.Option(False, help="Show tracebacks."),
) -> None:
    """Build an OE-CALVIN suite from a CALVIN dataset."""
    from oe_bench.build import build_suite

    def go():
        extra = {}
        if types is not None:
            extra["subsets"] = split_list(renamed(values.raw.get("subsets"), types, "--subsets", "--types"))
        config = values.build(BuildConfig, **extra)
        with progress_bar("sequences") as update:
            return build_suite(src, out, config, update, overwrite=overwrite, workers=workers)

    m = guarded(go, debug)
    counts = ", ".join(f"{t} {c['sequences']}" for t, c in m["counts"].items())
    typer.echo(f"{m['level']} suite: {counts} sequences -> {out}")
    missing = {task: d["fallback"] for task, d in m["assets"]["demos"].items() if d.get("fallback")}
    if missing:
        typer.echo("tasks without a demo in the level's scenes: "
                   + ", ".join(f"{t} ({how})" for t, how in missing.items()))
    objects = {o: d["fallback"] for o, d in m["assets"]["objects"].items() if d.get("fallback")}
    if objects:
        typer.echo("objects without an image in the level's scenes: " + ", ".join(f"{o} ({how})" for o, how in objects.items()))
    if m["fallbacks"]:
        typer.echo(f"{len(m['fallbacks'])} subtask fallbacks, listed in {out / 'manifest.json'} (fallbacks)")
    if m.get("no_simulator"):
        typer.echo(f"without the simulator: {m['no_simulator']}")


@app.command()
def info(suite: Path = typer.Argument(..., help="A suite folder."),
         debug: bool = typer.Option(False, help="Show tracebacks.")) -> None:
    """Sequences per subset and subtasks per task, against CALVIN's task frequencies."""
    from oe_bench.suite import open_suite, suite_info

    d = guarded(lambda: suite_info(open_suite(suite)), debug)
    table = Table(title=f"{d['level']} suite ({d['path']})")
    table.add_column("task")
    for t in d["subsets"]:
        table.add_column(t, justify="right")
    table.add_column("share", justify="right")
    table.add_column("CALVIN", justify="right")
    first = d["subsets"][0]
    for task, row in d["tasks"].items():
        table.add_row(task, *[str(row[t]) for t in d["subsets"]], f"{100 * row[first] / max(d['subtasks'][first], 1):.1f}%",
                      f"{100 * d['calvin_share'][task]:.1f}%")
    table.add_row("[bold]subtasks", *[f"[bold]{d['subtasks'][t]}" for t in d["subsets"]], "", "")
    table.add_row("[bold]sequences", *[f"[bold]{d['sequences'][t]}" for t in d["subsets"]], "", "")
    out_console.print(table)
    for t, kinds in d["fallbacks"].items():
        out_console.print(f"{t} fallbacks: " + ", ".join(f"{k} {n}" for k, n in sorted(kinds.items())))
    for t, n in d["approximate_goals"].items():
        out_console.print(f"{t} approximate goals: {n} (dataset frames built without calvin_env; "
                          "they need not show the chain's state)")
    out_console.print(f"seed {d['seed']}, {d['bytes'] / 1e6:.1f} MB, source {d['source']} ({d['fingerprint'][:12]})")


@app.command()
def show(suite: Path = typer.Argument(..., help="A suite folder."),
         sequence: int = typer.Option(..., "--sequence", "-n", help="Sequence id (its index in CALVIN's 1000)."),
         out: Path = typer.Option(..., "--out", "-o", help="PNG file to write."),
         subsets: Optional[str] = typer.Option(None, "--subsets", help="Comma-separated subsets to show (default: all)."),
         types: Optional[str] = typer.Option(None, "--types", hidden=True, help="Deprecated name of --subsets."),
         compare: Optional[Path] = typer.Option(None, help="A second suite (e.g. hard): draw both suites' VGR goals "
                                                           "of the sequence side by side, with scene and camera."),
         debug: bool = typer.Option(False, help="Show tracebacks.")) -> None:
    """Draw one sequence's five instructions in every subset, as a person reads them."""
    from oe_bench.show import show as draw
    from oe_bench.suite import open_suite

    def go():
        other = open_suite(compare) if compare is not None else None
        wanted = renamed(subsets, types, "--subsets", "--types")
        return draw(open_suite(suite), sequence, out, list(split_list(wanted)) if wanted else None, other)

    path = guarded(go, debug)
    typer.echo(f"wrote {path}")


app.command("eval")(eval_command)
app.command("serve-policy")(serve_policy_command)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
