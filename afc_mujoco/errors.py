"""The one base class of every error a user can cause (bad option, file, folder or part name).

The command line prints any `AfcMujocoError` as one line on stderr and exits with code 2, and an
`Interrupted` (Ctrl-C, with what was kept) as one line and exit code 130.
"""

from __future__ import annotations


class AfcMujocoError(Exception):
    """A user-facing error: its message is one line that names what is wrong.

    Line breaks in it (a TOML key, a file name or a value the user typed) are written as \\n.
    """

    def __init__(self, message: object = "", *args: object) -> None:
        super().__init__(str(message).replace("\r", "\\r").replace("\n", "\\n"), *args)


def one_line(error: BaseException) -> str:
    """The first line of an exception's message, or its type's name where it has none (a reply, a report)."""
    return (str(error).splitlines() or [type(error).__name__])[0]


class PartError(AfcMujocoError, ValueError):
    """An unknown controller or disturbance, or a part that cannot be loaded or built."""


class Interrupted(Exception):
    """Ctrl-C stopped a command: the message says what was kept and how to go on."""


class ArmFitError(PartError):
    """A part's value that is valid on its own but does not fit the scenario's arm (e.g. a torque
    vector with another number of components than the arm has joints)."""
