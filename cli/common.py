"""What every command line shares: the Typer app, one-line errors with exit code 2, progress bars, tables."""

from __future__ import annotations

import os
import sys
import warnings
from contextlib import contextmanager

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TaskProgressColumn, TextColumn, TimeRemainingColumn

from cli.failures import is_data_failure, one_line
from oe_data.errors import ConfigError, OEWarning

console = Console(stderr=True)  # progress, warnings and errors
out_console = Console()  # tables and results (stdout)


def make_app(help: str | None = None) -> typer.Typer:
    """A Typer app as every oe-vla command line makes it: help when run bare, no shell completion, plain errors."""
    options = {"help": help} if help is not None else {}  # unset, Typer takes the help from the command
    return typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False, **options)


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Our warnings as one line; others keep Python's format."""
    if issubclass(category, OEWarning):
        print(f"warning: {message}", file=sys.stderr)
    else:
        print(warnings.formatwarning(message, category, filename, lineno, line), end="", file=sys.stderr)


def guarded(fn, debug: bool = False):
    """Run `fn`; what the user can fix (our errors, OS errors, a bad file that numpy or pyarrow rejects) becomes
    one line on stderr and exit code 2. --debug (or OE_DEBUG=1) keeps the traceback; programming errors keep theirs."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", OEWarning)
            warnings.showwarning = _one_line_warning
            return fn()
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        raise typer.Exit(130) from None
    except Exception as exc:
        if debug or os.environ.get("OE_DEBUG") or not is_data_failure(exc):
            raise
        print(f"error: {one_line(exc)}", file=sys.stderr)
        raise typer.Exit(2) from None


@contextmanager
def progress_bar(unit: str = "frames"):
    """A rich progress bar; yields a callback(event, name, advance, total) as the library expects."""
    bar = Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn(unit),
        TaskProgressColumn(), TimeRemainingColumn(), console=console, transient=False,
        disable=not console.is_terminal and os.environ.get("OE_PROGRESS") != "1",
    )
    tasks: dict[str, int] = {}

    def update(event: str, name: str, advance: int, total: int) -> None:
        if name not in tasks:
            tasks[name] = bar.add_task(name, total=total)
        if event == "frames":
            bar.update(tasks[name], advance=advance, total=total)
        elif event == "done":
            bar.update(tasks[name], completed=total)

    with bar:
        yield update


def split_list(text: str) -> tuple[str, ...]:
    """'a, b,,c' -> ('a', 'b', 'c'): a comma-separated option value."""
    return tuple(t.strip() for t in text.split(",") if t.strip())


def renamed(value: str | None, deprecated: str | None, flag: str, old_flag: str) -> str | None:
    """An option's value given under its name or its deprecated one (old scripts); both at once is an error."""
    if value is not None and deprecated is not None:
        raise ConfigError(f"give {flag} only ({old_flag} is its deprecated name)")
    return deprecated if value is None else value
