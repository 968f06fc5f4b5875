"""Rollout node: full-robot execution of ranked bank candidates.

Not implemented yet: the arm embodiment, goal-set IK, planning and execution
are their own piece of work. Nothing here is started by `aa up`.
"""
