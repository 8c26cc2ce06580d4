"""The console script `afc-mujoco`: loads the command line, so that Ctrl-C while it loads is exit 130 too.

Importing the command line (MuJoCo, numpy, typer, rich) takes most of a second. An interrupt then
would end in a traceback, or worse inside an extension module's initialisation, which turns it
into an ImportError. So while it loads, Ctrl-C is only noted, and acted on once loading is done.
Only the standard library's `signal` and `sys` are imported before; a command that will record
starts its recording process first (`afc_mujoco.recording.process`, standard library only), so
that the process's imports run on the other core while the command line loads.
"""

from __future__ import annotations

import signal
import sys

RECORDING_COMMANDS = ("bench", "run")  # they write recording.rrd unless told --no-record


def _aborted() -> None:
    print("afc-mujoco: aborted", file=sys.stderr)
    sys.exit(130)


def records(argv: list[str]) -> bool:
    """Whether the arguments name a command that will record, read before typer parses them
    (a wrong guess costs only time: a process started for nothing, or one started later)."""
    words = iter(argv)
    for word in words:
        if word == "--engine":  # the one main option with a value
            next(words, None)
        elif not word.startswith("-"):
            return word in RECORDING_COMMANDS and not {"--no-record", "--help"} & set(argv)
    return False


def main() -> None:
    """Run `afc_mujoco.cli.app.main`; Ctrl-C at any point is one line on stderr and exit code 130."""
    noted: list[int] = []
    loading = signal.signal(signal.SIGINT, lambda signum, frame: noted.append(signum))
    try:
        if records(sys.argv[1:]):
            from afc_mujoco.recording.process import RecordingProcess

            RecordingProcess.start_early()
        from afc_mujoco.cli.app import main as run
    finally:
        signal.signal(signal.SIGINT, loading)
    if noted:
        _aborted()
    try:
        run()
    except KeyboardInterrupt:
        _aborted()
