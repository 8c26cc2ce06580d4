"""The recording process of `StreamedRecording`, seen from this process: started, kept, stopped.

On Linux, while this process runs no other thread and has not loaded rerun, the process is a fork
of this one (`ForkedServe`): it shares what is imported already (numpy, MuJoCo, this package), so
that only rerun is left to import, on the other core. Elsewhere it is a new interpreter, and this
module imports only the standard library, so that the command line can start one before its own
imports (`afc_mujoco.cli.entry`, `RecordingProcess.FORKS`): its imports then overlap with them.
What runs in it is `afc_mujoco.recording.stream._serve`.
"""

from __future__ import annotations

import atexit
import gc
import os
import pickle
import signal
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path
from typing import IO, Any

# Ctrl-C is the parent's to handle (it stops this process): ignored from the start, imports included.
_SERVE = ("import signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); "
          f"sys.path.insert(0, {str(Path(__file__).resolve().parents[2])!r}); "
          "from afc_mujoco.recording.stream import _serve; _serve()")


class RecordingProcess:
    """A recording process (`_serve`), and the file its stderr goes to, for the error messages."""

    idle: list[RecordingProcess] = []  # at most one, waiting for its next recording
    exiting: list[RecordingProcess] = []  # released: ending on their own, reaped once they have
    FORKS = sys.platform == "linux"  # where a process may be forked (if `ForkedServe.possible` then)

    def __init__(self) -> None:
        self.stderr = tempfile.TemporaryFile()
        self.recorded = False  # whether it was handed a recording (one that was not may still be importing)
        self.popen: subprocess.Popen[bytes] | ForkedServe
        try:
            if self.FORKS and ForkedServe.possible():
                self.popen = ForkedServe(self.stderr)
            else:
                self.popen = subprocess.Popen(
                    [sys.executable, "-c", _SERVE], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                    stderr=self.stderr, env={**os.environ, "MUJOCO_GL": "disable"})  # it never renders: no OpenGL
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

    def release(self) -> None:
        """Let this process, whose recording finished and which was told to exit after it, end on its
        own: its file is complete, so nothing here waits for its exit (about 10 ms, as rerun's memory
        is freed); it is reaped later (`reap_released`)."""
        self._close_pipes()
        self.stderr.close()
        self.exiting.append(self)
        self.reap_released()

    @classmethod
    def reap_released(cls) -> None:
        """Reap the released processes that have ended, without waiting for the others."""
        cls.exiting[:] = [process for process in cls.exiting if process.popen.poll() is None]

    def stop(self, *, kill: bool) -> None:
        """End the process (killed, or told by the end of its input) and reap it."""
        if kill and self.popen.poll() is None:
            self.popen.kill()
        self._close_pipes()
        try:
            self.popen.wait(timeout=None if kill else 10.0)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()
        self.stderr.close()

    def _close_pipes(self) -> None:
        for pipe in (self.popen.stdin, self.popen.stdout):
            try:
                if pipe:
                    pipe.close()
            except OSError:
                pass


class ForkedServe:
    """A fork of this process running `_serve` on two pipes, seen through the part of `subprocess.Popen`
    that RecordingProcess uses (pid, stdin, stdout, poll, wait, kill)."""

    def __init__(self, stderr: IO[bytes]) -> None:
        self_pid = os.getpid()
        inbox_read, inbox_write = os.pipe()
        reply_read, reply_write = os.pipe()
        for stream in (sys.stdout, sys.stderr):  # nothing buffered to be written twice
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        gc.freeze()  # the fork's collector leaves this process's objects alone (their finalizers: its files)
        try:
            with warnings.catch_warnings():  # Python 3.12+ warns of any thread the OS shows: here only native
                warnings.simplefilter("ignore", DeprecationWarning)  # ones such as OpenBLAS's, which it restarts
                pid = os.fork()
        except BaseException:
            for fd in (inbox_read, inbox_write, reply_read, reply_write):
                os.close(fd)
            raise
        finally:
            if os.getpid() == self_pid:
                gc.unfreeze()
        if pid == 0:  # the recording process
            _serve_forked(inbox_read, reply_write, stderr.fileno())
        os.close(inbox_read)
        os.close(reply_write)
        self.pid = pid
        self.stdin: IO[bytes] | None = os.fdopen(inbox_write, "wb")
        self.stdout: IO[bytes] | None = os.fdopen(reply_read, "rb")
        self.returncode: int | None = None

    @staticmethod
    def possible() -> bool:
        """Whether a fork is safe now: no other thread (it could hold a lock the fork would need), and
        rerun not loaded (its threads would be missing in the fork)."""
        return threading.active_count() == 1 and "rerun" not in sys.modules

    def poll(self) -> int | None:
        """The exit code (−signal if killed), or None while it runs."""
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped by someone else: its code is lost
                self.returncode = -1
                return self.returncode
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        """Wait for it to end [s at most, or subprocess.TimeoutExpired]; its exit code."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while (code := self.poll()) is None:
            if deadline is not None and time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(f"recording process {self.pid}", timeout or 0.0)
            time.sleep(0.005)
        return code

    def kill(self) -> None:
        if self.poll() is None:
            os.kill(self.pid, signal.SIGKILL)


def _serve_forked(inbox: int, reply: int, stderr: int) -> None:
    """In the fork: serve on the pipes, its output to stderr's file; never return into the parent's code."""
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle, as in `_SERVE`
        os.dup2(stderr, 2)
        os.dup2(stderr, 1)  # stray output must not reach the parent's terminal
        keep = {0, 1, 2, inbox, reply}
        for fd in (int(name) for name in os.listdir("/proc/self/fd")):  # the parent's other pipes and files:
            if fd not in keep:  # held open here, they would hide the end of another process's input
                try:
                    os.close(fd)
                except OSError:
                    pass
        from afc_mujoco.recording.stream import _serve

        _serve(os.fdopen(inbox, "rb"), os.fdopen(reply, "wb"))  # exits the process
    except BaseException:
        import traceback

        traceback.print_exc()
    finally:
        os._exit(1)  # `_serve` exits with 0 itself


@atexit.register
def stop_idle_processes() -> None:
    """At exit: stop the kept processes (killed if never handed a recording: it may still be importing);
    those released end on their own."""
    while RecordingProcess.idle:
        process = RecordingProcess.idle.pop()
        process.stop(kill=not process.recorded)
    RecordingProcess.reap_released()
