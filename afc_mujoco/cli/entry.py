"""The console script `afc-mujoco`: loads the command line, so that Ctrl-C while it loads is exit 130 too.

Importing the command line (MuJoCo, numpy, typer, rich) takes most of a second. An interrupt then
would end in a traceback, or worse inside an extension module's initialisation, which turns it
into an ImportError. So while it loads, Ctrl-C is only noted, and acted on once loading is done.
Only the standard library is imported before. A command that will record starts its recording
process (`afc_mujoco.recording.process`) as soon as it helps: on Linux a fork once the command line
is loaded (it shares those imports), elsewhere a new interpreter first, whose imports then run on
the other core while the command line loads.

At the end it exits without the interpreter's teardown (`exit_now`): after a run, freeing what numba,
MuJoCo and numpy hold took a third of a second on this machine, a quarter of `bench`'s wall time.
"""

from __future__ import annotations

import _thread
import atexit
import os
import signal
import sys
import threading
from typing import Any, NoReturn

from afc_mujoco.process_exit import exit_at_once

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


def _interrupts_are_never_swallowed() -> None:
    """Make a Ctrl-C that lands in a context whose exceptions Python only reports (a weakref callback
    at the end of an import, a __del__) interrupt the run anyway, instead of printing "Exception
    ignored in ..." and letting the run finish: the hook has another thread raise it again in the main
    thread, once this one has left the hook (raised from the hook itself, it would land in the hook)."""
    previous = sys.unraisablehook

    def hook(unraisable: Any) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            _thread.start_new_thread(_thread.interrupt_main, ())  # runs once it gets the GIL (5 ms)
        else:
            previous(unraisable)

    sys.unraisablehook = hook


def main() -> None:
    """Run `afc_mujoco.cli.app.main`; Ctrl-C at any point is one line on stderr and exit code 130."""
    noted: list[int] = []
    loading = signal.signal(signal.SIGINT, lambda signum, frame: noted.append(signum))
    # The command line never renders with MuJoCo: without this, importing mujoco imports glfw, which
    # starts a Python process to ask the GLFW library's version (30 ms; a Ctrl-C then is its fatal error).
    os.environ.setdefault("MUJOCO_GL", "disable")
    try:
        recording = records(sys.argv[1:])
        if recording:
            from afc_mujoco.recording.process import RecordingProcess

            if not RecordingProcess.FORKS:  # a new interpreter: its imports beside this one's
                RecordingProcess.start_early()
        from afc_mujoco.cli.app import main as run

        if recording and RecordingProcess.FORKS:  # a fork: of this process once it has imported the rest
            RecordingProcess.start_early()
    finally:
        signal.signal(signal.SIGINT, loading)
    if noted:
        _aborted()
    _interrupts_are_never_swallowed()
    try:
        run()
    except KeyboardInterrupt:
        _aborted()
    except SystemExit as stop:  # how the command line always ends
        exit_now(stop.code if isinstance(stop.code, int) else 0 if stop.code is None else 1)
    exit_now(0)


def exit_now(code: int) -> NoReturn:
    """Exit with code once the exit handlers have run and the output is flushed, skipping the rest of
    the interpreter's teardown: every file a command writes is closed (and renamed into place) by then.
    With a thread still running that Python would wait for, exit as Python does."""
    if any(not t.daemon for t in threading.enumerate() if t is not threading.main_thread()):
        sys.exit(code)
    atexit._run_exitfuncs()  # the recording processes kept, logging's, Dask's
    exit_at_once(code)
