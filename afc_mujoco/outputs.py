"""An output folder holds one run: the files of a run, a lock while one runs, replacing an old run.

| in the folder | written by |
| --- | --- |
| `results.json`, `timings.json` | bench, run, sweep |
| `recording.rrd` | bench, run (unless --no-record) |
| `results.csv`, `plan.json`, `INCOMPLETE`, `batches/batch-*.json` | sweep |
| `figures/*.png`, `figures/table.md` | sweep; report (its default --to) |
| `table.md`, `overview.png`, `path_*.png`, `track_error_*.png` | report into a folder of its own (`--to`) |
| `.*.partial` | a file being written, renamed into place when complete; one left behind by a killed run is removed by the next |

`OutputFolder.open` creates the folder and locks it (an exclusive flock on the folder itself, so
no lock file is left behind; released when the command ends, however it ends): a second bench,
run or sweep on the same folder while one runs is refused, whatever its options. `claim` then
refuses a folder that holds another run's files, or with replace removes them first
(results.json first, so that no stale pair of results.json and recording.rrd is ever left). A
name of a run's file taken by something else (a folder called results.json) is refused before
anything runs. Files the folder holds that are no run's (notes, other programs' files) are left
alone.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Callable
from pathlib import Path
from types import TracebackType

from afc_mujoco.results import OutputError, prepare_output_dir

try:
    import fcntl
except ImportError:  # Windows: no advisory locks; two commands on one folder are not detected
    fcntl = None  # type: ignore[assignment]

RUN_FILES = ("results.json", "recording.rrd", "timings.json", "results.csv", "plan.json", "INCOMPLETE")
RUN_FOLDERS = {"batches": ("batch-*.json",), "figures": ("*.png", "table.md")}
# what `report RUN --to FOLDER` writes into a folder of its own: a run's files too, where its table.md is
REPORT_AT_TOP = ("table.md", "overview.png", "path_*.png", "track_error_*.png")
LEFTOVERS = (".*.partial", ".write-check-*")


class FolderInUse(OutputError):
    """Another afc-mujoco command is running on this output folder."""


class FolderTaken(OutputError):
    """The output folder holds another run's files, or something in the place of one."""


class OutputFolder:
    """The locked output folder of one run (a context manager: the lock is released on exit)."""

    def __init__(self, path: Path, lock_fd: int) -> None:
        """path: the folder; lock_fd: the folder opened, holding its lock (closed by `close`)."""
        self.path = path
        self._lock_fd: int | None = lock_fd

    @classmethod
    def open(cls, path: Path) -> OutputFolder:
        """Create path if need be, lock it, and remove what killed runs left half-written."""
        path = prepare_output_dir(Path(path))
        try:
            fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        except OSError as error:
            raise OutputError(f"cannot write to output folder '{path}': {error.strerror or error}") from None
        try:
            _lock(fd, path)
            folder = cls(path, fd)
        except BaseException:
            os.close(fd)
            raise
        folder._remove_leftovers()
        return folder

    def __enter__(self) -> OutputFolder:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 traceback: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Release the lock."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # closing the descriptor releases its flock
            self._lock_fd = None

    def run_files(self) -> list[str]:
        """Names of the run files present (a folder's name with '/'), in RUN_FILES order."""
        present = [name for name in RUN_FILES if os.path.lexists(self.path / name)]
        for name, patterns in RUN_FOLDERS.items():
            folder = self.path / name
            if folder.is_dir() and any(any(folder.glob(p)) for p in patterns):
                present.append(f"{name}/")
        if self._report_at_top():
            present.append("a report's table.md and figures")
        return present

    def _report_at_top(self) -> list[Path]:
        """The files of a report written into this folder itself (`report RUN --to FOLDER`), if its table.md is."""
        if not (self.path / REPORT_AT_TOP[0]).is_file():
            return []
        return [path for pattern in REPORT_AT_TOP for path in self.path.glob(pattern)]

    def holds_sweep(self) -> bool:
        """Whether the folder holds a sweep (its plan.json)."""
        return (self.path / "plan.json").is_file()

    def claim(self, *, replace: bool, hint: str = "add --overwrite to replace it, or choose another --out") -> None:
        """Make the folder this run's: refuse another run's files (FolderTaken), or remove them if replace."""
        self.check_in_the_way()
        present = self.run_files()
        if not present:
            return
        if not replace:
            kind = "a sweep" if self.holds_sweep() else "a run"
            raise FolderTaken(f"'{self.path}' already holds {kind} ({', '.join(present)}): {hint}")
        self.clear()

    def check_in_the_way(self) -> None:
        """Refuse (FolderTaken) anything in the place of a run's file or folder."""
        for name in RUN_FILES:
            _must_be(self.path / name, stat.S_ISREG, "a file")
        for name in RUN_FOLDERS:
            _must_be(self.path / name, stat.S_ISDIR, "a folder")

    def clear(self) -> None:
        """Remove every run file (results.json first), then empty run folders."""
        try:
            for name in RUN_FILES:
                (self.path / name).unlink(missing_ok=True)
            for old in self._report_at_top():
                old.unlink()
            for name, patterns in RUN_FOLDERS.items():
                folder = self.path / name
                if not folder.is_dir():
                    continue
                for pattern in patterns:
                    for old in folder.glob(pattern):
                        old.unlink()
                if not any(folder.iterdir()):
                    folder.rmdir()
        except OSError as error:
            raise OutputError(f"cannot replace the run in '{self.path}': {error.strerror or error}: "
                              f"'{error.filename}'") from None

    def _remove_leftovers(self) -> None:
        """Temporary files of runs that were killed (nothing else writes here while the lock is held)."""
        for folder in (self.path, *(self.path / name for name in RUN_FOLDERS)):
            if not folder.is_dir():
                continue
            for pattern in LEFTOVERS:
                for old in folder.glob(pattern):
                    try:
                        old.unlink()
                    except OSError:
                        pass  # not ours to insist on: it is hidden and never read


def _lock(fd: int, path: Path) -> None:
    """Take the folder's lock (fd: the folder, opened) without waiting; FolderInUse if another holds it."""
    if fcntl is None:
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise FolderInUse(f"'{path}' is in use by another afc-mujoco command: wait for it to finish, "
                          "or choose another --out") from None
    except OSError:
        pass  # a file system without locks (some network ones): the run goes on unlocked


def _must_be(path: Path, is_kind: Callable[[int], bool], kind: str) -> None:
    """Refuse path unless it is missing or of this kind (a file: itself, not a link; a folder: where it leads)."""
    try:
        mode = (os.stat(path) if kind == "a folder" else os.lstat(path)).st_mode
    except FileNotFoundError:
        return
    except OSError as error:
        raise OutputError(f"cannot read '{path}': {error.strerror or error}") from None
    if not is_kind(mode):
        raise FolderTaken(f"'{path}' is in the way: a run writes {kind} there; move it away or choose another --out")
