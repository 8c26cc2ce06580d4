"""The recording process of `StreamedRecording`, seen from this process: started, kept, stopped.

Only the standard library, so that the command line can start it before its own imports
(`afc_mujoco.cli.entry`): its import of numpy, MuJoCo and rerun then overlaps with them. What
runs in it is `afc_mujoco.recording.stream._serve`.
"""

from __future__ import annotations

import atexit
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

# Ctrl-C is the parent's to handle (it stops this process): ignored from the start, imports included.
_SERVE = ("import signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); "
          f"sys.path.insert(0, {str(Path(__file__).resolve().parents[2])!r}); "
          "from afc_mujoco.recording.stream import _serve; _serve()")


class RecordingProcess:
    """A recording process (`_serve`), and the file its stderr goes to, for the error messages."""

    idle: list[RecordingProcess] = []  # at most one, waiting for its next recording

    def __init__(self) -> None:
        self.stderr = tempfile.TemporaryFile()
        self.recorded = False  # whether it was handed a recording (one that was not may still be importing)
        try:
            self.popen = subprocess.Popen(
                [sys.executable, "-c", _SERVE], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.stderr,
                env={**os.environ, "MUJOCO_GL": "disable"})  # it never renders: skip importing OpenGL
        except BaseException:
            self.stderr.close()
            raise

    @classmethod
    def start_early(cls) -> None:
        """Start a process now and keep it for the first recording (`take`), unless one is kept already.

        An error here is left for that recording to meet again and report."""
        if not cls.idle:
            try:
                cls.idle.append(cls())
            except OSError:
                pass

    @classmethod
    def take(cls) -> RecordingProcess:
        """An idle process (started early, or of an earlier recording) if one is still there, or a new one."""
        while cls.idle:
            process = cls.idle.pop()
            if process.popen.poll() is None:
                break
            process.stop(kill=True)
        else:
            process = cls()
        process.recorded = True
        return process

    def park(self) -> None:
        """Keep this process, whose recording finished, for the next one (or stop it if one is kept)."""
        if self.popen.poll() is None and not self.idle:
            self.idle.append(self)
        else:
            self.stop(kill=False)

    def reply(self) -> tuple[str, Any]:
        """The process's reply to a recording's end: ("ok", None) or ("error", one line)."""
        try:  # the reply, not the end of the output: the process may still be exiting
            kind, message = pickle.load(self.popen.stdout)  # type: ignore[arg-type]
            return kind, message
        except Exception:  # no reply: the process ended early
            code = self.popen.wait()
            self.stderr.seek(0)
            lines = [line.strip() for line in self.stderr.read().decode(errors="replace").splitlines()]
            last = next((line for line in reversed(lines) if line), None)
            return "error", f"the recording process ended with exit code {code}" + (f": {last}" if last else "")

    def stop(self, *, kill: bool) -> None:
        """End the process (killed, or told by the end of its input) and reap it."""
        if kill and self.popen.poll() is None:
            self.popen.kill()
        for pipe in (self.popen.stdin, self.popen.stdout):
            try:
                if pipe:
                    pipe.close()
            except OSError:
                pass
        try:
            self.popen.wait(timeout=None if kill else 10.0)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()
        self.stderr.close()


@atexit.register
def stop_idle_processes() -> None:
    """At exit: stop the kept processes (killed if never handed a recording: it may still be importing)."""
    while RecordingProcess.idle:
        process = RecordingProcess.idle.pop()
        process.stop(kill=not process.recorded)
