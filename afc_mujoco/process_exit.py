"""Leaving a process without the interpreter's teardown (standard library only).

After a run, freeing what numba, MuJoCo and numpy hold took a third of a second on this project's
machine. A process whose files are closed and whose output is written need not wait for it: the
command line at its end (`cli/entry.py`, `exit_now`) and a sweep's pool workers (`sweep/executors.py`).
"""

from __future__ import annotations

import os
import sys
from typing import NoReturn


def exit_at_once(code: int) -> NoReturn:
    """Flush stdout and stderr, then end the process with code: no exit handler and no teardown run after."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (`| head`), a closed stream
            pass
    os._exit(code)
