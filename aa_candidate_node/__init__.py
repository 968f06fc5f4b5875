"""Coordinator node: owns the bank lifecycle from grounding to the recorded bag."""
