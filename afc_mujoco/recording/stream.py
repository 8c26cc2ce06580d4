"""Writing a recording while the simulation runs: a second process receives blocks of trace rows.

See `StreamedRecording`.
"""

from __future__ import annotations

import os
import pickle
import queue
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from afc_mujoco.errors import one_line
from afc_mujoco.recording.entities import APPLICATION_ID
from afc_mujoco.recording.plane import hand_reference
from afc_mujoco.recording.process import RecordingProcess
from afc_mujoco.recording.writer import (
    BLOCK_ARRAYS,
    INCOMPLETE,
    SENSED,
    FileWriterWatch,
    RecordingLog,
    TraceRows,
    check_one_file,
    commit_file,
    ends_with_footer,
)
from afc_mujoco.results import OutputError, case_record, create_temporary, versions
from afc_mujoco.sim.scenario import Scenario
from afc_mujoco.sim.simulation import ScenarioResult
from afc_mujoco.sim.traces import TraceBlock
from afc_mujoco.user_parts import load_parts, loaded_parts

# --- writing while the simulation runs -------------------------------------------------------------

HANDOVER_WAIT_S = 0.01  # [s] at most, for an idle sending thread to take a block


class StreamedRecording:
    """A recording written by a second process while the simulation runs, block after block.

        with StreamedRecording(path, scenarios, command="bench") as recording:
            results = simulate(scenarios, on_block=recording.add)
            recording.finish(results)
            ...  # write what depends on the recording being complete

    The recording process starts here (unless one was started early, `RecordingProcess.start_early`),
    so that it imports rerun while this one simulates (it is handed the scenarios' joint reference,
    not to integrate it again). `add`
    hands it each TraceBlock (pickled here, sent by a thread, so the simulation never waits on
    the pipe); it logs the blocks as whole columns on the other core, joining those that queued
    up, so that when the run ends only the last block, each case's info and static path, and
    the flush are left. `finish` waits for the file, then renames it into place. Leaving the
    `with` block without that (an error, Ctrl-C) stops the process and removes the temporary file.

    keep_process: after a recording that finished, keep the process for the next
    StreamedRecording of this Python process (it has rerun imported already; an idle one waits
    for its next file, and exits with this process). False: it exits with this recording.
    """

    def __init__(self, path: Path, scenarios: Sequence[Scenario], *, command: str,
                 keep_process: bool = True) -> None:
        if not scenarios:
            raise ValueError("a recording needs at least one scenario")
        check_one_file(scenarios)
        self.path = path
        self.keep_process = keep_process
        self.temporary = create_temporary(path, "recording")
        self._outbox: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self._waiting = False  # whether the sending thread waits for a message (then `_taken` tells it took one)
        self._taken = threading.Event()
        self._committed = self._closed = False
        measured = any(not s.sensors.ideal for s in scenarios)
        self._arrays = tuple(n for n in BLOCK_ARRAYS if measured or n not in SENSED.values())
        self._sender: threading.Thread | None = None
        try:
            self._process = RecordingProcess.take()
        except BaseException as error:
            self.temporary.unlink(missing_ok=True)
            if isinstance(error, OSError):
                raise OutputError(f"cannot write recording '{path}': cannot start a process: {error}") from None
            raise
        try:
            self._sender = threading.Thread(target=self._send, name="afc-mujoco recording", daemon=True)
            self._sender.start()
            self._put(("parts", loaded_parts()))  # the user's parts, which the scenarios' parameters name
            self._put(("start", {"temporary": str(self.temporary), "scenarios": list(scenarios),
                                 "reference": scenarios[0].reference(),  # theirs too (`check_one_file`)
                                 "command": command, "versions": versions(), "keep": keep_process}))
        except BaseException:  # not yet in a `with` block: clean up here
            self.close()
            raise

    def add(self, block: TraceBlock) -> None:
        """`simulate`'s on_block: hand the block's rows to the recording process (copied now).

        If the sending thread is idle, wait until it has the block (tens of µs): the numpy path holds
        the GIL between blocks, so the thread could otherwise only start sending at the next one (the
        compiled loop releases it while it runs)."""
        idle = self._waiting
        self._taken.clear()
        self._put(("rows", {"start": block.start, "scenarios": block.scenarios,
                            "diverged_at_s": block.diverged_at_s,
                            **{name: getattr(block, name) for name in self._arrays}}))
        if idle:
            self._taken.wait(HANDOVER_WAIT_S)

    def finish(self, results: Sequence[ScenarioResult],
               record: Callable[[ScenarioResult], dict[str, Any]] = case_record) -> Path:
        """Send the results' records, wait for the file and rename it to path; OutputError if it fails."""
        assert self._sender is not None
        self._put(("end", [record(r) for r in results]))  # each case's info: the records results.json holds
        self._outbox.put(None)
        self._sender.join()
        kind, message = self._process.reply()
        if kind != "ok":
            raise OutputError(f"cannot write recording '{self.path}': {message}")
        commit_file(self.temporary, self.path)
        self._committed = True
        return self.path

    def close(self) -> None:
        """Keep or release the process of a finished recording; otherwise stop it and remove the temporary file."""
        if self._closed:
            return
        self._closed = True
        if self._committed and self.keep_process:
            self._process.park()
        elif self._committed:
            self._process.release()
        else:
            self._process.stop(kill=True)
        if self._sender is not None:
            self._outbox.put(None)  # a sender still waiting for messages (after an error) ends
            self._sender.join()
        if not self._committed:
            self.temporary.unlink(missing_ok=True)

    def __enter__(self) -> StreamedRecording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _put(self, message: tuple[str, Any]) -> None:
        self._outbox.put(pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL))

    def _send(self) -> None:
        """The sending thread: messages into the process's stdin until None."""
        pipe = self._process.popen.stdin
        assert pipe is not None
        try:
            while True:
                self._waiting = True
                data = self._outbox.get()
                self._waiting = False
                self._taken.set()
                if data is None:
                    break
                pipe.write(data)  # the GIL is released while the pipe takes it: the simulation goes on
                pipe.flush()
        except OSError:  # the process ended: finish() reports why
            pass


def _serve(source: Any = None, reply: Any = None) -> None:
    """The recording process of StreamedRecording: pickled messages on source (default: stdin),
    replies on reply (default: stdout; then stray output goes to stderr instead).

    For each recording: ("start", header), ("rows", block) …, ("end", records), answered by
    ("ok", None) once the file is complete, or ("error", one line). After an "ok" of a header
    with "keep", it waits for the next "start"; otherwise, and at the end of its input, it exits.
    When the input ends in the middle of a recording (the parent is gone), it removes the
    temporary file and replies nothing.
    """
    _off_the_parents_core()  # before any thread starts, so that they all inherit it
    if reply is None:
        reply = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
        os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # stray output must not mix with the replies
    inbox: queue.SimpleQueue[tuple[str, Any] | None] = queue.SimpleQueue()
    threading.Thread(target=_receive, args=(source or sys.stdin.buffer, inbox), daemon=True).start()
    import rerun  # noqa: F401  # now, not once the first header is here: a process started early has time for it

    while (message := inbox.get()) is not None:
        kind, header = message
        if kind == "unreadable":
            outcome: tuple[str, Any] | None = ("error", header)
        elif kind != "start":
            continue
        else:
            try:
                outcome = _write_stream(header, inbox)
            except Exception as error:  # the bindings raise RuntimeError, ValueError, OSError
                outcome = ("error", one_line(error))
        if outcome is None:
            Path(header["temporary"]).unlink(missing_ok=True)
            break
        pickle.dump(outcome, reply)
        reply.flush()
        if outcome[0] != "ok" or not header.get("keep"):
            break
    os._exit(0)  # every file is closed: skip the interpreter's teardown (0.1 s with rerun loaded)


def _off_the_parents_core() -> None:
    """Run this process's threads (and those started later) on the cores the parent is not on.

    While logging, rerun works on two threads (ours and its file writer): on two cores, they
    would take turns with the simulation on its core. A lower priority would not do: with another
    program on the second core, the recording would fall behind and the end would wait for it.
    Linux only, and only where there is a core to spare.
    """
    if not hasattr(os, "sched_setaffinity"):
        return
    try:
        allowed = os.sched_getaffinity(0)
        with open(f"/proc/{os.getppid()}/stat") as stat:  # field 39: the core it last ran on
            parent_core = int(stat.read().rsplit(")", 1)[1].split()[36])
        if allowed - {parent_core}:
            os.sched_setaffinity(0, allowed - {parent_core})
    except (OSError, ValueError, IndexError):
        pass  # only an optimisation


def _receive(source: Any, inbox: queue.SimpleQueue) -> None:
    """Unpickle messages from source into inbox as they arrive; None at the end. The user's parts ("parts")
    are loaded here, before the messages that name them are unpickled; a message that cannot be (a part
    that does not load here) is put as ("unreadable", one line), and ends the input."""
    try:
        while True:
            kind, payload = pickle.load(source)
            if kind == "parts":
                load_parts(payload)
            else:
                inbox.put((kind, payload))
    except EOFError:  # the end, or the parent died mid-way through a message
        pass
    except Exception as error:  # the parent's recording waits for the reply: say why
        inbox.put(("unreadable", f"it cannot read the scenarios: {one_line(error)}"))
    inbox.put(None)


def _write_stream(header: dict[str, Any], inbox: queue.SimpleQueue) -> tuple[str, Any] | None:
    """One recording from its "start" header to its "end": the outcome, or None if the input ended."""
    import rerun as rr

    _off_the_parents_core()  # again: a kept process's parent may have moved; rerun's new threads follow
    rec = rr.RecordingStream(APPLICATION_ID)
    watch = FileWriterWatch()
    try:
        rec.save(header["temporary"])
    except RuntimeError as error:
        return "error", str(error)
    watch.start()
    scenarios = header["scenarios"]
    hand_reference(scenarios[0], header["reference"])  # not integrated again here
    log = RecordingLog(rec, scenarios)
    log.start(header["command"], header["versions"])
    rows = scenarios[0].simulation.n_steps + 1  # state rows of the whole run
    pending: list[dict[str, Any]] = []
    laid_out = False  # the layout, at the first moment with no rows waiting (before them, if they are late)
    with open(header["temporary"], "rb") as written:
        while True:
            if not laid_out and inbox.empty():
                log.layout()
                laid_out = True
            if (message := inbox.get()) is None:
                return None
            kind, payload = message
            if kind == "rows":
                pending.append(payload)
                if not inbox.empty():
                    continue  # a backlog (say, while rerun was imported): one pass for all of it
                # Each pass costs a call per entity: join blocks until they are as many rows as are
                # still to come (a few passes in all), so that the last pass before the end is done
                # before it, and the end is left with only the last block (where the process keeps up:
                # beside the compiled engine on two cores it falls behind by a few thousand rows). The
                # first block goes at once: its pass also pays each entity's first costs (its style).
                received = payload["start"] + len(payload["time_s"])
                if pending[0]["start"] > 0 and received - pending[0]["start"] < rows - received:
                    continue
                log.rows(TraceRows.of_blocks(pending, scenarios))
                pending = []
                if received == rows:
                    continue  # the last rows: the end follows at once, and the disconnect flushes
                if not watch.call(rec.flush):
                    return "error", INCOMPLETE
                _write_back(written.fileno())
            elif kind == "unreadable":
                return "error", payload
            elif kind == "end":
                if pending:
                    log.rows(TraceRows.of_blocks(pending, scenarios))
                if not laid_out:
                    log.layout()
                log.end(payload)
                # flushes and closes the file; rerun only logs a failed write
                if not watch.call(rec.disconnect) or not ends_with_footer(written.fileno()):
                    return "error", INCOMPLETE
                return "ok", None


def _write_back(fd: int) -> None:
    """Have the kernel write out what the file holds so far, while the simulation runs.

    Renaming a file over an existing one makes ext4 start writing out all of the new file first
    (about 10 ms for 18 MB, at the very end); written out pass by pass, little is left by then.
    """
    try:
        (os.fdatasync if hasattr(os, "fdatasync") else os.fsync)(fd)
    except OSError:
        pass  # only an optimisation
