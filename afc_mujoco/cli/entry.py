"""The console script `afc-mujoco`: loads the command line, so that Ctrl-C while it loads is exit 130 too.

Importing the command line (MuJoCo, numpy, typer, rich) takes most of a second. An interrupt then
would end in a traceback, or worse inside an extension module's initialisation, which turns it
into an ImportError. So while it loads, Ctrl-C is only noted, and acted on once loading is done.
Only the standard library's `signal` and `sys` are imported before.
"""

from __future__ import annotations

import signal
import sys


def _aborted() -> None:
    print("afc-mujoco: aborted", file=sys.stderr)
    sys.exit(130)


def main() -> None:
    """Run `afc_mujoco.cli.app.main`; Ctrl-C at any point is one line on stderr and exit code 130."""
    noted: list[int] = []
    loading = signal.signal(signal.SIGINT, lambda signum, frame: noted.append(signum))
    try:
        from afc_mujoco.cli.app import main as run
    finally:
        signal.signal(signal.SIGINT, loading)
    if noted:
        _aborted()
    try:
        run()
    except KeyboardInterrupt:
        _aborted()
