"""Rollout node: full-robot execution of ranked bank candidates.

``node.py`` is the ROS plumbing (/aa/collect_rollouts, /aa/rollouts, bags);
``workers.py`` the pool of PyBullet worker processes; ``collection.py`` the
pure pieces of a collection (bank choice, pruning, VQA part names). The
episodes themselves are the skills' executors (``Skill.executor``:
:mod:`aa_core.skills.grasp.executor`, :mod:`aa_core.skills.dex_grasp.executor`)
on the frame of :mod:`aa_core.rollout.episode`.
"""
