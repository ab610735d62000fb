"""Subset name -> its spec. Adding a subset is one module in this folder (defining SUBSET) and one line here.

The order of MODULES is the one canonical subset order: of shard sets, suites, reports, sheets and options.
"""

from __future__ import annotations

import importlib

from oe_data.errors import ConfigError
from oe_data.subsets.base import Subset

MODULES = {
    "lang": "oe_data.subsets.lang",
    "vos": "oe_data.subsets.vos",
    "oif": "oe_data.subsets.oif",
    "vdl": "oe_data.subsets.vdl",
    "vgr": "oe_data.subsets.vgr",
}
_ADDED: dict[str, Subset] = {}  # registered at run time (plug-ins, tests), after the built-in ones


def names() -> tuple[str, ...]:
    """Every registered subset, in the canonical order (modules are not imported)."""
    return (*MODULES, *_ADDED)


def get(name: str) -> Subset:
    """The spec of subset `name`; ConfigError naming the choices when there is none."""
    if name in _ADDED:
        return _ADDED[name]
    if name not in MODULES:
        raise ConfigError(f"unknown subset '{name}'; choose from {', '.join(names())}")
    return importlib.import_module(MODULES[name]).SUBSET


def register(subset: Subset) -> None:
    """Add a subset at run time (after the built-in ones in the canonical order)."""
    if subset.name in names():
        raise ValueError(f"subset '{subset.name}' is already registered")
    _ADDED[subset.name] = subset


def unregister(name: str) -> None:
    """Remove a subset added with `register`."""
    del _ADDED[name]


def ordered(selected) -> tuple[str, ...]:
    """`selected` in the canonical order."""
    return tuple(s for s in names() if s in set(selected))


def with_suite_rows() -> tuple[str, ...]:
    """The subsets a suite can render, in the canonical order."""
    return tuple(s for s in names() if get(s).suite_row is not None)
