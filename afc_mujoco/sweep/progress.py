"""How a sweep shows its progress: nothing, plain lines (not a terminal), or a rich progress bar."""

from __future__ import annotations

import sys
import time
from typing import Any, Protocol, TextIO


class SweepProgress(Protocol):
    """What a sweep reports while it runs (all calls from the calling thread).

    start's counts are of the whole sweep, with what earlier invocations finished (`*_done`),
    so that a resumed sweep counts batches, scenarios and arm-steps alike.
    """

    def start(self, *, arm_steps: int, arm_steps_done: int, scenarios: int, scenarios_done: int, batches: int,
              batches_done: int, executor: str, workers: int) -> None: ...

    def advance(self, arm_steps: int) -> None: ...

    def batch_done(self, scenarios: int) -> None: ...

    def close(self) -> None: ...


def start_line(*, arm_steps: int, arm_steps_done: int, scenarios: int, scenarios_done: int, batches: int,
               batches_done: int, executor: str, workers: int) -> str:
    """What a sweep is about to run, each count as 'to run of total'; and why workers stay idle, if some do."""
    todo = batches - batches_done
    idle = (f", {todo} busy: too small a sweep to gain from cutting it further" if 0 < todo < workers else "")
    return (f"sweep: {scenarios - scenarios_done} of {scenarios} scenarios to run, in {todo} of {batches} batches, "
            f"{arm_steps - arm_steps_done:,} of {arm_steps:,} arm-steps, {executor} executor, "
            f"{workers} worker{'s' if workers != 1 else ''}{idle}")


def rate_text(arm_steps_per_s: float) -> str:
    """'1.23 M arm-steps/s', '4.1 k arm-steps/s' or '950 arm-steps/s': a small rate not shown as zero."""
    if arm_steps_per_s >= 1e6:
        return f"{arm_steps_per_s / 1e6:.2f} M arm-steps/s"
    if arm_steps_per_s >= 1e3:
        return f"{arm_steps_per_s / 1e3:.1f} k arm-steps/s"
    return f"{arm_steps_per_s:.0f} arm-steps/s"


class _Rate:
    """Arm-steps per second since the first steps came back: the workers' start and the loop's compiling, which
    come before them, left out (the rest of the sweep will not pay them again)."""

    def __init__(self) -> None:
        self.first: tuple[float, int] | None = None  # (when, steps done by then)

    def per_s(self, steps: int) -> float | None:
        """The rate once steps have come back twice (None before)."""
        now = time.perf_counter()
        if self.first is None:
            self.first = (now, steps)
            return None
        since, before = self.first
        return (steps - before) / (now - since) if now > since and steps > before else None


def whole_percent(done: int, total: int) -> int:
    """Per cent of total done, rounded down, so that 100 % is the end (7/8 batches at 99.6 % said 100 %)."""
    return min(100 * done // max(total, 1), 100)


class NoProgress:
    """Reports nothing."""

    def start(self, **_: Any) -> None:
        pass

    def advance(self, arm_steps: int) -> None:
        pass

    def batch_done(self, scenarios: int) -> None:
        pass

    def close(self) -> None:
        pass


class PlainProgress:
    """One line per finished batch (and at most every `every_s` seconds otherwise): for logs and pipes."""

    def __init__(self, stream: TextIO | None = None, every_s: float = 10.0) -> None:
        self.stream = stream or sys.stderr
        self.every_s = every_s

    def start(self, *, arm_steps: int, arm_steps_done: int, scenarios: int, scenarios_done: int, batches: int,
              batches_done: int, executor: str, workers: int) -> None:
        self.total, self.steps, self.steps_run = max(arm_steps, 1), arm_steps_done, 0
        self.rate = _Rate()
        self.per_s: float | None = None
        self.scenarios, self.scenarios_done = scenarios, scenarios_done
        self.batches, self.batches_done = batches, batches_done
        self.started = self.last = time.perf_counter()
        self._print(start_line(arm_steps=arm_steps, arm_steps_done=arm_steps_done, scenarios=scenarios,
                               scenarios_done=scenarios_done, batches=batches, batches_done=batches_done,
                               executor=executor, workers=workers))

    def advance(self, arm_steps: int) -> None:
        self.steps += arm_steps
        self.steps_run += arm_steps
        self.per_s = self.rate.per_s(self.steps_run)
        if time.perf_counter() - self.last >= self.every_s:
            self._status()

    def batch_done(self, scenarios: int) -> None:
        self.batches_done += 1
        self.scenarios_done += scenarios
        self._status()

    def _status(self) -> None:
        self.last = now = time.perf_counter()
        elapsed = now - self.started
        percent = whole_percent(self.steps, self.total)  # of the arm-steps, running batches' too
        left = self.total - self.steps
        eta = f", ETA {left / self.per_s:.0f} s" if self.per_s and left > 0 else ""
        self._print(f"sweep: {self.batches_done}/{self.batches} batches, {self.scenarios_done}/{self.scenarios} "
                    f"scenarios, {percent} %, {elapsed:.0f} s elapsed{eta}")

    def _print(self, text: str) -> None:
        print(text, file=self.stream, flush=True)

    def close(self) -> None:
        pass


class RichProgress:
    """A progress bar with rate and ETA, for a terminal."""

    def __init__(self, console: Any = None) -> None:
        self.console = console
        self.progress: Any = None

    def start(self, *, arm_steps: int, arm_steps_done: int, scenarios: int, scenarios_done: int, batches: int,
              batches_done: int, executor: str, workers: int) -> None:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.console = self.console or Console(stderr=True)
        self.steps, self.done, self.total = 0, arm_steps_done, max(arm_steps, 1)
        self.rate = _Rate()
        self.scenarios, self.scenarios_done = scenarios, scenarios_done
        self.console.print(start_line(arm_steps=arm_steps, arm_steps_done=arm_steps_done, scenarios=scenarios,
                                      scenarios_done=scenarios_done, batches=batches, batches_done=batches_done,
                                      executor=executor, workers=workers), markup=False, highlight=False)
        self.progress = Progress(
            TextColumn("[bold]sweep"), BarColumn(), TextColumn("[progress.percentage]{task.fields[percent]:>3d}%"),
            TextColumn("{task.fields[scenarios]} scenarios"), TextColumn("{task.fields[rate]}"),
            TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(), console=self.console,
        )
        self.progress.start()
        self.task = self.progress.add_task("sweep", total=self.total, completed=arm_steps_done,
                                           scenarios=self._done(), rate="", percent=self._percent())

    def _percent(self) -> int:
        return whole_percent(self.done, self.total)

    def _done(self) -> str:
        return f"{self.scenarios_done}/{self.scenarios}"

    def advance(self, arm_steps: int) -> None:
        self.steps += arm_steps
        self.done += arm_steps
        per_s = self.rate.per_s(self.steps)
        if per_s is None:
            self.progress.update(self.task, advance=arm_steps, percent=self._percent())
        else:
            self.progress.update(self.task, advance=arm_steps, rate=rate_text(per_s), percent=self._percent())

    def batch_done(self, scenarios: int) -> None:
        self.scenarios_done += scenarios
        self.progress.update(self.task, scenarios=self._done())

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()
            self.progress = None


# --- running ------------------------------------------------------------------------------------
