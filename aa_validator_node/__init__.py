"""Validator node: physics checks of action candidates in PyBullet DIRECT (one process per core)."""
