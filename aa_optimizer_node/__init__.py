"""Optimizer node: action templates, collision rejection and repair."""
