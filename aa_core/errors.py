"""One exception hierarchy for the whole core.

Nodes catch ``AnnotateError`` at their boundary and answer with its message;
anything else escaping a stage is a bug.
"""


class AnnotateError(Exception):
    """Base class of every error the core raises on bad input."""


class AssetError(AnnotateError):
    """The asset cannot be found, read or turned into usable geometry."""


class ConfigError(AnnotateError):
    """A parameter file or request parameter is missing or out of range."""


class SimulationError(AnnotateError):
    """The physics engine could not set up a scene (not: a grasp that failed)."""
