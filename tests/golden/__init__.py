"""Committed golden outputs of the fixture (a shard set and a suite): a format change must update them on purpose."""
