"""The ``validation`` and ``robustness`` blocks of a multi-finger skill, read without PyBullet.

:mod:`aa_core.hand.validation` runs them; they live here because every
process that reads an embodiment file (the CLI among them, whose stdout may
be JSON) would otherwise import PyBullet, which prints on stdout when loaded.
"""
from __future__ import annotations

from dataclasses import dataclass

from aa_core.embodiment import build_block, check_bounds
from aa_core.errors import ConfigError


@dataclass(frozen=True)
class HandValidationParams:
    """The ``validation`` block of a multi-finger skill (see ``config/embodiments/allegro_right.yaml``)."""

    protocol: str
    time_step: float
    pregrasp_steps: int
    grasp_steps: int
    squeeze_steps: int
    settle_steps: int
    hold_steps: int
    lift_height: float
    lift_steps: int
    max_drop: float
    penetration_tol: float

    @classmethod
    def from_block(cls, block: dict, where: str = "validation") -> "HandValidationParams":
        params = build_block(cls, block, where)
        if params.protocol != "floating_hand_lift":
            raise ConfigError(f"{where}.protocol: expected 'floating_hand_lift', got {params.protocol!r}")
        check_bounds(params, where, ("time_step",), 0, strict=True)
        check_bounds(params, where, ("grasp_steps", "squeeze_steps", "lift_steps"), 1)
        check_bounds(params, where, ("pregrasp_steps", "settle_steps", "hold_steps", "lift_height", "max_drop",
                                     "penetration_tol"), 0)
        return params


@dataclass(frozen=True)
class RobustnessParams:
    """The ``robustness`` block: ``gravity_directions`` loads of ``gravity_scale`` g, ``gravity_steps`` each."""

    gravity_directions: int
    gravity_scale: float
    gravity_steps: int
    slip_tol: float

    @classmethod
    def from_block(cls, block: dict, where: str = "robustness") -> "RobustnessParams":
        params = build_block(cls, block, where)
        check_bounds(params, where, ("gravity_directions", "gravity_steps"), 1)
        check_bounds(params, where, ("gravity_scale", "slip_tol"), 0, strict=True)
        return params
