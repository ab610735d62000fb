"""Typer options built from config dataclasses: name, type, default and help read from the field, defaults stated once.

The library states each default; the command line follows it.
"""

from __future__ import annotations

import ast
import functools
import inspect
import io
import os
import re
import textwrap
import tokenize
import types
import typing
from dataclasses import MISSING, Field, dataclass, fields
from pathlib import Path
from typing import Any, Callable, Optional

import typer
from rich.markup import escape

VALUES = "values"  # the parameter of the decorated function that the generated options replace


@dataclass(frozen=True)
class Opt:
    """How one dataclass field differs on the command line from what its name, type and default give."""

    flags: tuple[str, ...] = ()  # option names, e.g. ("--out", "-o"); default: --kebab-case of the field
    argument: bool = False  # a positional argument instead of an option
    type: Any = None  # the type the command line parses (e.g. str for a field that `parse` turns into a dict)
    # (text, field default) -> field value; with it the option defaults to None and an absent option gives the
    # field's default.
    parse: Optional[Callable[[Any, Any], Any]] = None
    show: Optional[Callable[[Any], str]] = None  # field default -> how --help shows it
    note: str = ""  # appended to the field's help (e.g. the syntax of a parsed value)
    hidden: bool = False  # not on the command line: the field's default applies


def field_help(cls: type) -> dict[str, str]:
    """Each field's help: the comment beside its line, or the comment lines right above it."""
    source = textwrap.dedent(inspect.getsource(cls))
    lines = source.splitlines()
    comments = {tok.start[0]: tok.string.lstrip("#").strip()
                for tok in tokenize.generate_tokens(io.StringIO(source).readline) if tok.type == tokenize.COMMENT}
    body = ast.parse(source).body[0].body
    out = {}
    for node in body:
        if not isinstance(node, ast.AnnAssign) or not isinstance(node.target, ast.Name):
            continue
        if node.end_lineno in comments and not lines[node.end_lineno - 1].lstrip().startswith("#"):
            out[node.target.id] = comments[node.end_lineno]
            continue
        above, row = [], node.lineno - 1
        while row in comments and lines[row - 1].lstrip().startswith("#"):
            above.insert(0, comments[row])
            row -= 1
        out[node.target.id] = " ".join(above)
    return out


def sentence(text: str) -> str:
    """'per device' -> 'Per device.': a comment as a help sentence."""
    text = text.strip()
    if not text:
        return ""
    text = text[0].upper() + text[1:]
    return text if text.endswith((".", "?", "!")) else text + "."


def default_of(f: Field) -> Any:
    """A field's current default (its factory called); ... when it has none."""
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:
        return f.default_factory()
    return ...


def _cli_type(hint: Any) -> Any:
    """`X | None` as typing.Optional[X], which every Typer version reads."""
    if isinstance(hint, types.UnionType):
        args = [a for a in hint.__args__ if a is not type(None)]
        return Optional[args[0]] if len(args) == 1 else hint
    return hint


def flag(name: str, spec: Opt) -> str:
    """The option a field is given as: its first flag, or --kebab-case of its name."""
    return spec.flags[0] if spec.flags else "--" + name.replace("_", "-")


def _parameter(f: Field, hint: Any, helptext: str, spec: Opt, flags: dict[str, str]) -> inspect.Parameter:
    """The Typer parameter of one field; other fields named in its help are written as their options."""
    default = default_of(f)
    parsed = spec.parse is not None and default is not ...
    cli_default = None if parsed else default
    if spec.show is not None:
        show: bool | str = spec.show(default)
    else:
        show = str(default) if parsed and default not in (None, [], ()) else True
    text = " ".join(t for t in (sentence(helptext), spec.note) if t)
    text = escape(re.sub(r"\b[a-z]+(?:_[a-z]+)+\b", lambda m: flags.get(m.group(), m.group()), text))
    if isinstance(show, str):
        show = escape(show)
    if spec.argument:
        info = typer.Argument(cli_default, help=text, show_default=show)
    else:
        info = typer.Option(cli_default, *spec.flags, help=text, show_default=show)
    annotation = spec.type if spec.type is not None else _cli_type(hint)
    return inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=info, annotation=annotation)


def _plain(value: Any) -> Any:
    """Paths as the strings the configs store (configs are saved as JSON)."""
    if isinstance(value, Path):
        return os.fspath(value)
    if isinstance(value, (list, tuple)) and any(isinstance(v, Path) for v in value):
        return [os.fspath(v) if isinstance(v, Path) else v for v in value]
    return value


class Values:
    """The raw command-line values of the generated options; `build` turns them into a config."""

    def __init__(self, raw: dict[str, Any], specs: dict[str, Opt]):
        self.raw, self.specs = raw, specs

    def build(self, cls: type, **extra: Any) -> Any:
        """An instance of `cls` from the values (parsers applied; an absent parsed option gives the default)."""
        kwargs = {}
        for f in fields(cls):
            spec = self.specs.get(f.name, Opt())
            if spec.hidden or f.name not in self.raw:
                continue
            value = self.raw[f.name]
            if spec.parse is not None:
                value = default_of(f) if value is None else spec.parse(value, default_of(f))
            kwargs[f.name] = _plain(value)
        return cls(**kwargs | extra)


class _Command:
    """A Typer callback whose options are the fields of `classes`, read each time Typer builds the command."""

    def __init__(self, fn: Callable, classes: tuple[type, ...], specs: dict[str, Opt]):
        functools.update_wrapper(self, fn)
        self.__annotations__ = {}
        self.fn, self.classes, self.specs = fn, classes, specs
        names = [f.name for cls in classes for f in fields(cls)]
        unknown = set(specs) - set(names)
        if unknown or len(names) != len(set(names)):
            raise TypeError(f"{fn.__name__}: options for no field ({sorted(unknown)}) or a field name used twice")

    def field_parameters(self) -> list[inspect.Parameter]:
        """One parameter per field that is not hidden, in the classes' field order."""
        out = []
        flags = {f.name: flag(f.name, self.specs.get(f.name, Opt())) for cls in self.classes for f in fields(cls)
                 if "_" in f.name and not self.specs.get(f.name, Opt()).hidden}
        for cls in self.classes:
            hints, helps = typing.get_type_hints(cls), field_help(cls)
            for f in fields(cls):
                spec = self.specs.get(f.name, Opt())
                if not spec.hidden:
                    out.append(_parameter(f, hints[f.name], helps.get(f.name, ""), spec, flags))
        return out

    @property
    def __signature__(self) -> inspect.Signature:
        own = inspect.signature(self.fn, eval_str=True)
        params = []
        for p in own.parameters.values():
            params += self.field_parameters() if p.name == VALUES else [p.replace(kind=inspect.Parameter.KEYWORD_ONLY)]
        return inspect.Signature(params)

    def __call__(self, **kwargs: Any) -> Any:
        own = inspect.signature(self.fn).parameters
        values = {k: v for k, v in kwargs.items() if k not in own}
        return self.fn(**{k: v for k, v in kwargs.items() if k in own}, **{VALUES: Values(values, self.specs)})


def from_dataclasses(*classes: type, options: dict[str, Opt] | None = None) -> Callable[[Callable], _Command]:
    """Decorator: the function's `values` parameter becomes one option per field of `classes` (see Opt)."""

    def wrap(fn: Callable) -> _Command:
        if VALUES not in inspect.signature(fn).parameters:
            raise TypeError(f"{fn.__name__} needs a '{VALUES}' parameter where the generated options go")
        return _Command(fn, classes, dict(options or {}))

    return wrap
