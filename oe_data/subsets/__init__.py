"""Subsets: one module per subset (its spec, its conversion builder, its instruction shared with suites) + a registry."""

from oe_data.subsets.base import BuildContext, PlanItem, Subset
from oe_data.subsets.registry import get, names, register, unregister

__all__ = ["BuildContext", "PlanItem", "Subset", "get", "names", "register", "unregister"]
