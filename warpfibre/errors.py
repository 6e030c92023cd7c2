"""Exceptions a user can catch by name.

Every error message names the offending field and value.
"""

from __future__ import annotations


class WarpFibreError(Exception):
    """Base class of every warpfibre error."""


class InputError(WarpFibreError, ValueError):
    """A user argument or file field is invalid (the message names it and its value)."""


class NetworkCannotBearShear(WarpFibreError):
    """The network cannot carry the imposed shear.

    ``reason`` is one of ``"no-load-path"`` (no connected path of segments
    between the bottom and top walls, or no winding path in a fully periodic
    cell), ``"floating-clusters"`` (clusters attached to neither wall, when
    pruning them was not allowed) or ``"mechanism"`` (hinged networks: the
    stiffness matrix has zero-energy modes beyond the allowed ones).
    ``details`` carries numbers (cluster counts, eigenvalue ratios ...).
    """

    def __init__(self, reason: str, message: str, details: dict | None = None):
        super().__init__(f"network cannot bear shear ({reason}): {message}")
        self.reason = reason
        self.message = message
        self.details = dict(details or {})

    def __reduce__(self):  # survives pickling (raised in a worker process, re-raised in the caller)
        return (type(self), (self.reason, self.message, self.details))


class ConvergenceError(WarpFibreError):
    """An iterative solve did not reach its tolerance.

    ``history`` holds the residual (and energy-error estimate) history, so the
    failure can be inspected instead of silently returning a wrong answer.
    """

    def __init__(self, message: str, history: dict | None = None):
        super().__init__(message)
        self.history = dict(history or {})

    def __reduce__(self):
        return (type(self), (self.args[0], self.history))
