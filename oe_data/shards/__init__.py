"""Shard sets: ShardSetWriter (parts through the one atomic writer, the manifest last), the manifest and the reader
used by the trainer; the tables' schemas and row codecs are oe_data/schema.py."""

from oe_data.shards.reader import ShardSet, open

__all__ = ["ShardSet", "open"]
