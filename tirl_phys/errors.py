"""User-facing errors.

Anything raised as :class:`InputError` is the user's to fix (a bad file, an
unreachable goal, a wrong checkpoint).  The CLI prints its message on one line
and exits with code 2, never a traceback.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input: the message names the file, agent or cell at fault."""

    exit_code = 2


class ScenarioError(InputError):
    """A scenario that is malformed or cannot be solved in principle."""
