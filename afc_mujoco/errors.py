"""The one base class of every error a user can cause (bad option, file, folder or part name).

The command line prints any `AfcMujocoError` as one line on stderr and exits with code 2.
"""

from __future__ import annotations


class AfcMujocoError(Exception):
    """A user-facing error: its message is one line that names what is wrong."""


class PartError(AfcMujocoError, ValueError):
    """An unknown controller or disturbance, or a part that cannot be loaded or built."""
