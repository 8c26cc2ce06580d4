"""Running a sweep into a folder: each finished batch kept on disk, the results files, resume.

| file (in the output folder) | what |
| --------------------------- | ---- |
| `plan.json`                 | the sweep: every scenario's parameters and the batches; written first |
| `batches/batch-NNNNN.json`  | one finished batch's results, written atomically as soon as it finishes |
| `results.csv`               | one row per scenario: `index`, every parameter of `sweep.parameters` (empty where it does not apply), `stable`, `diverged_at_s`, `mean_error_m`, `rms_error_m`, `max_error_m` [m] |
| `results.json`              | the same scenarios with their full parameters as `results.case_record` writes them, the versions, `complete` |
| `timings.json`              | wall time and arm-steps per second of the last invocation: the one file that changes between runs |
| `figures/*.png`             | heat maps and line plots of the mean track error (extra `plot`) |
| `INCOMPLETE`                | present while batches are missing (after Ctrl-C or a failure), with the command that finishes the sweep |

`results.csv` and `results.json` hold nothing time-dependent: the same sweep gives byte-identical
files, whether it ran in one go, was interrupted and resumed, or ran on a cluster. After an
interruption they hold every finished scenario and say `complete: false`; `--resume` runs only
the missing batches and rewrites them whole.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, TextIO

from afc_mujoco.errors import AfcMujocoError
from afc_mujoco.results import case_record, prepare_output_dir, versions, write_atomic, write_json
from afc_mujoco.sim.metrics import TrackingMetrics
from afc_mujoco.sim.simulation import ScenarioResult
from afc_mujoco.sweep.executors import DEFAULT_BATCH_SIZE, Batch, Executor, plan_batches
from afc_mujoco.sweep.parameters import (
    Point,
    SweepError,
    controller_part,
    format_value,
    parameters,
    scenarios_of,
    varying,
)
from afc_mujoco.sweep.spec import FigureSpec, SweepSpec, fingerprint

PLAN_FORMAT = "afc-mujoco sweep plan v1"
RESULTS_FORMAT = "afc-mujoco sweep results v1"
METRICS = ("stable", "diverged_at_s", "mean_error_m", "rms_error_m", "max_error_m")


# --- the plan and the folder --------------------------------------------------------------------


@dataclass(frozen=True)
class Plan:
    """What a sweep runs: its scenarios' parameters, their batches (indices), its figures."""

    points: list[Point]
    batches: list[tuple[int, ...]]
    figures: FigureSpec = field(default_factory=FigureSpec)

    @property
    def fingerprint(self) -> str:
        return fingerprint(self.points)

    def to_json(self) -> dict[str, Any]:
        return {
            "format": PLAN_FORMAT,
            "fingerprint": self.fingerprint,
            "figures": {"heatmap": [list(p) for p in self.figures.heatmaps], "line": list(self.figures.lines)},
            "batches": [list(b) for b in self.batches],
            "scenarios": self.points,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Plan:
        if data.get("format") != PLAN_FORMAT:
            raise SweepError(f"plan.json is not a {PLAN_FORMAT} file")
        figures = data.get("figures", {})
        plan = cls(
            points=_points(data["scenarios"]),
            batches=[tuple(b) for b in data["batches"]],
            figures=FigureSpec(tuple(tuple(p) for p in figures.get("heatmap", [])),  # type: ignore[misc]
                               tuple(figures.get("line", []))),
        )
        if plan.fingerprint != data.get("fingerprint"):
            raise SweepError("plan.json was changed by hand: its scenarios do not match its fingerprint")
        return plan


def _points(stored: list[dict[str, Any]]) -> list[Point]:
    """Points of a plan.json as it stored them (a user's controllers loaded first, so that they build)."""
    try:
        for point in stored:
            if point.get("controller") is not None:
                controller_part(str(point["controller"]))
    except AfcMujocoError as error:
        raise SweepError(f"plan.json names a controller that cannot be loaded: {error}") from None
    return [dict(point) for point in stored]


class RunFolder:
    """The files of one sweep in its output folder (see the module docstring)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.plan_file = path / "plan.json"
        self.batch_dir = path / "batches"
        self.marker = path / "INCOMPLETE"

    def has_plan(self) -> bool:
        return self.plan_file.is_file()

    def load_plan(self) -> Plan:
        if not self.has_plan():
            raise SweepError(f"no sweep to resume in '{self.path}' (it has no plan.json)")
        try:
            return Plan.from_json(json.loads(self.plan_file.read_text(encoding="utf-8")))
        except (ValueError, KeyError, TypeError) as error:
            raise SweepError(f"cannot read '{self.plan_file}': {error}") from None

    def start(self, plan: Plan) -> None:
        """Clear what an earlier sweep left here and write the new plan."""
        for name in ("results.csv", "results.json", "timings.json"):
            (self.path / name).unlink(missing_ok=True)
        if self.batch_dir.is_dir():
            for old in self.batch_dir.glob("batch-*.json"):
                old.unlink()
        figure_dir = self.path / "figures"
        if figure_dir.is_dir():
            for old in figure_dir.glob("*.png"):
                old.unlink()
        self.batch_dir.mkdir(exist_ok=True)
        self.mark_incomplete()
        write_json(self.plan_file, plan.to_json())

    def mark_incomplete(self) -> None:
        text = ("This sweep is not finished: results.csv and results.json hold only the finished scenarios.\n"
                f"Finish it with:  afc-mujoco sweep --resume --out {self.path}\n")
        write_atomic(self.marker, lambda file: file.write(text))

    def batch_file(self, batch_id: int) -> Path:
        return self.batch_dir / f"batch-{batch_id:05d}.json"

    def save_batch(self, plan: Plan, batch: Batch, records: list[dict[str, Any]]) -> None:
        """Persist one finished batch atomically."""
        self.batch_dir.mkdir(exist_ok=True)
        write_json(self.batch_file(batch.batch_id), {
            "fingerprint": plan.fingerprint, "batch": batch.batch_id, "indices": list(batch.indices),
            "results": records,
        })

    def finished(self, plan: Plan) -> dict[int, list[dict[str, Any]]]:
        """Records of the batches already on disk that belong to this plan (others are ignored)."""
        done: dict[int, list[dict[str, Any]]] = {}
        for batch_id, indices in enumerate(plan.batches):
            path = self.batch_file(batch_id)
            if not path.is_file():
                continue
            try:
                data = json.loads(path.read_text(encoding="utf-8"))
            except ValueError:
                continue
            if (data.get("fingerprint") == plan.fingerprint and tuple(data.get("indices", ())) == indices
                    and [r.get("index") for r in data.get("results", [])] == list(indices)):
                done[batch_id] = data["results"]
        return done


def result_record(index: int, result: ScenarioResult) -> dict[str, Any]:
    """What a batch file keeps of one scenario's result."""
    m = result.metrics
    return {
        "index": index,
        "stable": result.stable,
        "diverged_at_s": result.diverged_at_s,
        "mean_error_m": m.mean_error_m if m else None,
        "rms_error_m": m.rms_error_m if m else None,
        "max_error_m": m.max_error_m if m else None,
        "peak_current_a": result.peak_current_a,
    }


def _result_of(scenario: Any, record: dict[str, Any]) -> ScenarioResult:
    metrics = None
    if record["mean_error_m"] is not None:
        metrics = TrackingMetrics(record["mean_error_m"], record["rms_error_m"], record["max_error_m"])
    return ScenarioResult(scenario=scenario, stable=record["stable"], diverged_at_s=record["diverged_at_s"],
                          metrics=metrics, traces=None, peak_current_a=record.get("peak_current_a"))


def write_results(out: Path, plan: Plan, scenarios: Sequence[Any], records: dict[int, dict[str, Any]]) -> None:
    """results.csv and results.json of the scenarios whose records exist, in index order."""
    done = sorted(records)
    complete = len(done) == len(plan.points)
    rows = []
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    names = list(plan.points[0]) if plan.points else list(parameters())
    writer.writerow(["index", *names, *METRICS])
    for index in done:
        point, record = plan.points[index], records[index]
        writer.writerow([index, *(format_value(point.get(name)) for name in names),
                         *(format_value(record[name]) for name in METRICS)])
        rows.append({"index": index, "sweep": point, **case_record(_result_of(scenarios[index], record))})
    payload: dict[str, Any] = {
        "format": RESULTS_FORMAT,
        "versions": versions(),
        "complete": complete,
        "scenarios_total": len(plan.points),
        "scenarios_done": len(done),
        "swept": varying(plan.points),
    }
    if not complete:
        missing = sorted(set(range(len(plan.points))) - set(done))
        payload["missing_indices"] = missing
    payload["scenarios"] = rows
    write_atomic(out / "results.csv", lambda file: file.write(text.getvalue()))
    write_json(out / "results.json", payload)


# --- progress -----------------------------------------------------------------------------------


class SweepProgress(Protocol):
    """What a sweep reports while it runs (all calls from the calling thread)."""

    def start(self, *, arm_steps: int, scenarios: int, scenarios_done: int, batches: int,
              batches_done: int, executor: str, workers: int) -> None: ...

    def advance(self, arm_steps: int) -> None: ...

    def batch_done(self, scenarios: int) -> None: ...

    def close(self) -> None: ...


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

    def start(self, *, arm_steps: int, scenarios: int, scenarios_done: int, batches: int,
              batches_done: int, executor: str, workers: int) -> None:
        self.total, self.steps = max(arm_steps, 1), 0
        self.scenarios, self.scenarios_done = scenarios, scenarios_done
        self.batches, self.batches_done = batches, batches_done
        self.started = self.last = time.perf_counter()
        todo = batches - batches_done
        self._print(f"sweep: {scenarios - scenarios_done} of {scenarios} scenarios to run in {todo} batches, "
                    f"{arm_steps:,} arm-steps, {executor} executor, {workers} workers")

    def advance(self, arm_steps: int) -> None:
        self.steps += arm_steps
        if time.perf_counter() - self.last >= self.every_s:
            self._status()

    def batch_done(self, scenarios: int) -> None:
        self.batches_done += 1
        self.scenarios_done += scenarios
        self._status()

    def _status(self) -> None:
        self.last = now = time.perf_counter()
        elapsed = now - self.started
        fraction = min(self.steps / self.total, 1.0)
        eta = f", ETA {elapsed / fraction - elapsed:.0f} s" if 0 < fraction < 1 else ""
        self._print(f"sweep: {self.batches_done}/{self.batches} batches, {self.scenarios_done}/{self.scenarios} "
                    f"scenarios, {100 * fraction:.0f} %, {elapsed:.0f} s elapsed{eta}")

    def _print(self, text: str) -> None:
        print(text, file=self.stream, flush=True)

    def close(self) -> None:
        pass


class RichProgress:
    """A progress bar with rate and ETA, for a terminal."""

    def __init__(self, console: Any = None) -> None:
        self.console = console
        self.progress: Any = None

    def start(self, *, arm_steps: int, scenarios: int, scenarios_done: int, batches: int,
              batches_done: int, executor: str, workers: int) -> None:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            Progress,
            TaskProgressColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.console = self.console or Console(stderr=True)
        self.started = time.perf_counter()
        self.steps = 0
        self.scenarios, self.scenarios_done = scenarios, scenarios_done
        self.console.print(f"sweep: {scenarios - scenarios_done} of {scenarios} scenarios in "
                           f"{batches - batches_done} batches, {arm_steps:,} arm-steps, "
                           f"{executor} executor, {workers} workers")
        self.progress = Progress(
            TextColumn("[bold]sweep"), BarColumn(), TaskProgressColumn(),
            TextColumn("{task.fields[scenarios]} scenarios"), TextColumn("{task.fields[rate]}"),
            TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(), console=self.console,
        )
        self.progress.start()
        self.task = self.progress.add_task("sweep", total=max(arm_steps, 1), scenarios=self._done(), rate="")

    def _done(self) -> str:
        return f"{self.scenarios_done}/{self.scenarios}"

    def advance(self, arm_steps: int) -> None:
        self.steps += arm_steps
        elapsed = time.perf_counter() - self.started
        rate = f"{self.steps / elapsed / 1e6:.2f} M arm-steps/s" if elapsed > 0 else ""
        self.progress.update(self.task, advance=arm_steps, rate=rate)

    def batch_done(self, scenarios: int) -> None:
        self.scenarios_done += scenarios
        self.progress.update(self.task, scenarios=self._done())

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()
            self.progress = None


# --- running ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepOutcome:
    """How a sweep invocation ended."""

    out: Path
    complete: bool
    scenarios_total: int
    scenarios_done: int
    scenarios_stable: int
    batches_total: int
    batches_run: int
    arm_steps_run: int
    wall_time_s: float
    figures: tuple[Path, ...] = ()
    figure_note: str | None = None


class SweepInterrupted(Exception):
    """Ctrl-C during a sweep: every finished batch is on disk; outcome says how far it got."""

    def __init__(self, outcome: SweepOutcome) -> None:
        super().__init__(f"interrupted: {outcome.scenarios_done} of {outcome.scenarios_total} scenarios are in "
                         f"'{outcome.out}'; finish with: afc-mujoco sweep --resume --out {outcome.out}")
        self.outcome = outcome


def run_sweep(
    spec: SweepSpec | None,
    out: Path,
    *,
    executor: Executor,
    batch_size: int = DEFAULT_BATCH_SIZE,
    resume: bool = False,
    overwrite: bool = False,
    progress: SweepProgress | None = None,
    draw: bool = True,
    figures: FigureSpec | None = None,
) -> SweepOutcome:
    """Run a sweep into the folder out (see the module docstring) and return how it ended.

    resume: finish the sweep already in out (spec, if given, must describe the same scenarios).
    Without resume, a folder holding another sweep is refused unless overwrite. draw: draw the
    figures at the end; figures: draw these instead of the spec's (or the plan's). Raises
    SweepInterrupted on Ctrl-C after writing what finished; other failures propagate after the
    same.
    """
    progress = progress or NoProgress()
    out = prepare_output_dir(out)
    folder = RunFolder(out)
    if resume:
        plan = folder.load_plan()
        if spec is not None and fingerprint(spec.points()) != plan.fingerprint:
            raise SweepError(f"'{out}' holds a different sweep than the one given: drop the parameters to "
                             "resume it as it was, or choose another --out")
        scenarios = scenarios_of(plan.points)
        if figures is not None and (figures.heatmaps or figures.lines):
            plan = dataclasses.replace(plan, figures=figures)
            write_json(folder.plan_file, plan.to_json())
    else:
        if spec is None:
            raise SweepError("no sweep given: pass a TOML file and/or --param options")
        if folder.has_plan() and not overwrite:
            raise SweepError(f"'{out}' already holds a sweep: add --resume to finish it, or --overwrite to replace it")
        points = spec.points()
        scenarios = scenarios_of(points)
        planned = plan_batches(scenarios, batch_size=batch_size, workers=executor.workers)
        wanted = figures if figures is not None and (figures.heatmaps or figures.lines) else spec.figures
        plan = Plan(points=points, batches=[b.indices for b in planned], figures=wanted)
        folder.start(plan)
    batches = [Batch(i, indices, tuple(scenarios[j] for j in indices)) for i, indices in enumerate(plan.batches)]
    finished = folder.finished(plan)
    todo = [b for b in batches if b.batch_id not in finished]
    records = {r["index"]: r for batch_records in finished.values() for r in batch_records}
    ran: list[Batch] = []

    def on_result(batch: Batch, results: list[ScenarioResult]) -> None:
        batch_records = [result_record(i, r) for i, r in zip(batch.indices, results, strict=True)]
        folder.save_batch(plan, batch, batch_records)
        records.update((r["index"], r) for r in batch_records)
        ran.append(batch)
        progress.batch_done(len(batch.indices))

    progress.start(arm_steps=sum(b.arm_steps for b in todo), scenarios=len(plan.points),
                   scenarios_done=len(records), batches=len(batches), batches_done=len(finished),
                   executor=executor.name, workers=executor.workers)
    start = time.perf_counter()
    try:
        executor.run(todo, on_result, progress.advance)
    except BaseException as error:
        progress.close()
        outcome = _finish(folder, plan, scenarios, records, ran, len(batches), time.perf_counter() - start,
                          executor, draw=False)
        if isinstance(error, KeyboardInterrupt):
            raise SweepInterrupted(outcome) from None
        raise
    progress.close()
    return _finish(folder, plan, scenarios, records, ran, len(batches), time.perf_counter() - start,
                   executor, draw=draw)


def _finish(folder: RunFolder, plan: Plan, scenarios: Sequence[Any], records: dict[int, dict[str, Any]],
            ran: list[Batch], batches_total: int, wall_time_s: float, executor: Executor, *,
            draw: bool) -> SweepOutcome:
    """Write the results (complete or not), the marker, the figures and timings.json."""
    out = folder.path
    write_results(out, plan, scenarios, records)
    complete = len(records) == len(plan.points)
    figure_paths: tuple[Path, ...] = ()
    note = None
    if complete:
        folder.marker.unlink(missing_ok=True)
        if draw:
            from afc_mujoco.sweep.figures import FigureError, draw_sweep_figures

            try:
                figure_paths = tuple(draw_sweep_figures(out / "results.json", plan.figures, out / "figures"))
            except FigureError as error:
                note = str(error)
    else:
        folder.mark_incomplete()
    arm_steps = sum(b.arm_steps for b in ran)
    write_json(out / "timings.json", {
        "wall_time_s": wall_time_s,
        "batches_run": len(ran),
        "scenarios_run": sum(len(b.indices) for b in ran),
        "arm_steps_run": arm_steps,
        "arm_steps_per_s": arm_steps / wall_time_s if wall_time_s > 0 else None,
        "executor": executor.name,
        "workers": executor.workers,
    })
    return SweepOutcome(
        out=out, complete=complete, scenarios_total=len(plan.points), scenarios_done=len(records),
        scenarios_stable=sum(1 for r in records.values() if r["stable"]), batches_total=batches_total,
        batches_run=len(ran), arm_steps_run=arm_steps, wall_time_s=wall_time_s, figures=figure_paths,
        figure_note=note,
    )


