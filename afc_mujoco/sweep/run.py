"""Running a sweep into a folder: each finished batch kept on disk, the results files, resume.

| file (in the output folder) | what |
| --------------------------- | ---- |
| `plan.json`                 | the sweep: every scenario's parameters and the batches; written first |
| `batches/batch-NNNNN.json`  | one finished batch's results, written atomically as soon as it finishes |
| `results.csv`               | one row per scenario: `index`, every parameter of `sweep.parameters` (empty where it does not apply), `stable`, `diverged_at_s`, `mean_error_m`, `rms_error_m`, `max_error_m` [m] |
| `results.json`              | the same scenarios with their full parameters as `results.case_record` writes them, the versions, `complete` |
| `timings.json`              | wall time, compiling time and arm-steps per second of the last invocation: the one file that changes between runs |
| `figures/*.png`             | heat maps and line plots of the mean track error (extra `plot`) |
| `INCOMPLETE`                | present while batches are missing (after Ctrl-C, a dead worker, or a failure once a batch had finished: a new sweep that fails before leaves no file), with the command that finishes the sweep |

The folder holds this one sweep (`outputs`): it is locked while the sweep runs, a folder holding
another run (a sweep, a bench) is refused unless --resume (the same sweep) or --overwrite (whose
old files are removed first), and a sweep too large for the machine (`limits`) is refused before
anything is written.

`results.csv` and `results.json` hold nothing time-dependent: the same sweep gives byte-identical
files, whether it ran in one go, was interrupted and resumed, or ran on a cluster. After an
interruption they hold every finished scenario and say `complete: false`; `--resume` runs only
the missing batches and rewrites them whole.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import io
import json
import shlex
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from afc_mujoco.errors import AfcMujocoError, Interrupted
from afc_mujoco.kernel.law import engine
from afc_mujoco.limits import check_sweep, steps
from afc_mujoco.outputs import OutputFolder
from afc_mujoco.paper.bench import paper_record
from afc_mujoco.results import arm_steps_per_s, outcome, versions, write_atomic, write_json
from afc_mujoco.sim.metrics import TrackingMetrics
from afc_mujoco.sim.simulation import ScenarioResult
from afc_mujoco.sweep.executors import DEFAULT_BATCH_SIZE, Batch, Executor, SweepWorkerDied, plan_batches
from afc_mujoco.sweep.parameters import (
    Point,
    SweepError,
    controller_part,
    format_value,
    parameters,
    scenarios_of,
    varying,
)
from afc_mujoco.sweep.progress import NoProgress, SweepProgress
from afc_mujoco.sweep.spec import FigureSpec, SweepSpec, fingerprint

PLAN_FORMAT = "afc-mujoco sweep plan v1"
RESULTS_FORMAT = "afc-mujoco sweep results v1"
METRICS = ("stable", "diverged_at_s", "mean_error_m", "rms_error_m", "max_error_m")
RESULTS_FILES = ("results.csv", "results.json")


# --- the plan and the folder --------------------------------------------------------------------


@dataclass(frozen=True)
class Plan:
    """What a sweep runs: its scenarios' parameters, their batches (indices), its figures."""

    points: list[Point]
    batches: list[tuple[int, ...]]
    figures: FigureSpec = field(default_factory=FigureSpec)

    @functools.cached_property
    def fingerprint(self) -> str:
        """`spec.fingerprint` of the points, computed once (every batch file carries it)."""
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
    def from_json(cls, data: Any) -> Plan:
        """The plan a plan.json holds; SweepError if it is of another shape or was changed by hand."""
        if not isinstance(data, dict) or data.get("format") != PLAN_FORMAT:
            raise SweepError(f"it is not a {PLAN_FORMAT} file")
        stored, batches, figures = data.get("scenarios"), data.get("batches"), data.get("figures", {})
        if not (isinstance(stored, list) and all(isinstance(point, dict) for point in stored)):
            raise SweepError("its scenarios are not a list of parameter tables")
        if not (isinstance(batches, list) and all(isinstance(b, list) and b and all(_is_int(i) for i in b)
                                                  for b in batches)
                and sorted(i for b in batches for i in b) == list(range(len(stored)))):
            raise SweepError("its batches do not cut its scenarios into parts")
        if not (isinstance(figures, dict) and _is_list_of(figures.get("heatmap", []), _is_pair)
                and _is_list_of(figures.get("line", []), lambda x: isinstance(x, str))):
            raise SweepError("its figures are not heat maps (pairs of names) and lines (names)")
        plan = cls(
            points=_points(stored),
            batches=[tuple(b) for b in batches],
            figures=FigureSpec(tuple(tuple(p) for p in figures.get("heatmap", [])),  # type: ignore[misc]
                               tuple(figures.get("line", []))),
        )
        if plan.fingerprint != data.get("fingerprint"):
            raise SweepError("it was changed by hand: its scenarios do not match its fingerprint")
        return plan


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number_or_none(value: Any) -> bool:
    return value is None or (isinstance(value, int | float) and not isinstance(value, bool))


def _is_pair(value: Any) -> bool:
    return isinstance(value, list) and len(value) == 2 and all(isinstance(x, str) for x in value)


def _is_list_of(value: Any, check: Any) -> bool:
    return isinstance(value, list) and all(check(x) for x in value)


def _points(stored: list[dict[str, Any]]) -> list[Point]:
    """Points of a plan.json as it stored them (a user's controllers loaded first, so that they build)."""
    try:
        for point in stored:
            if point.get("controller") is not None:
                controller_part(str(point["controller"]))
    except AfcMujocoError as error:
        raise SweepError(f"it names a controller that cannot be loaded: {error}") from None
    return [dict(point) for point in stored]


def resume_command(out: Path) -> str:
    """The command that finishes the sweep in out, quoted for a POSIX shell (a path with spaces pastes whole)."""
    return f"afc-mujoco sweep --resume --out {shlex.quote(str(out))}"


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
        except SweepError as error:
            raise SweepError(f"cannot resume from '{self.plan_file}': {error}") from None
        except (OSError, ValueError) as error:  # not JSON
            raise SweepError(f"cannot read '{self.plan_file}': {error}") from None

    def start(self, plan: Plan) -> None:
        """Write the new plan into a folder that holds no other run (`OutputFolder.claim`)."""
        self.batch_dir.mkdir(exist_ok=True)
        self.mark_incomplete()
        write_json(self.plan_file, plan.to_json(), item_per_line=True)

    def mark_incomplete(self) -> None:
        text = ("This sweep is not finished: results.csv and results.json hold only the finished scenarios.\n"
                f"Finish it with:  {resume_command(self.path)}\n")
        write_atomic(self.marker, lambda file: file.write(text))

    def batch_file(self, batch_id: int) -> Path:
        return self.batch_dir / f"batch-{batch_id:05d}.json"

    def save_batch(self, plan: Plan, batch: Batch, records: list[dict[str, Any]]) -> None:
        """Persist one finished batch atomically."""
        self.batch_dir.mkdir(exist_ok=True)
        write_json(self.batch_file(batch.batch_id), {
            "fingerprint": plan.fingerprint, "batch": batch.batch_id, "indices": list(batch.indices),
            "results": records,
        }, item_per_line=True)

    def complete(self, plan: Plan) -> bool:
        """Whether the sweep ran to its end: every batch on disk, both results files written, no marker."""
        return (not self.marker.exists() and all((self.path / name).is_file() for name in RESULTS_FILES)
                and len(self.finished(plan)) == len(plan.batches))

    def finished(self, plan: Plan) -> dict[int, list[dict[str, Any]]]:
        """Records of the batches already on disk that belong to this plan (others are ignored)."""
        done: dict[int, list[dict[str, Any]]] = {}
        for batch_id, indices in enumerate(plan.batches):
            path = self.batch_file(batch_id)
            if not path.is_file():
                continue
            try:
                data = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            if (isinstance(data, dict) and data.get("fingerprint") == plan.fingerprint
                    and data.get("indices") == list(indices) and _are_records(data.get("results"), indices)):
                done[batch_id] = data["results"]
        return done


def _are_records(results: Any, indices: tuple[int, ...]) -> bool:
    """Whether a batch file's results are `result_record`s of these indices (else the batch runs again)."""
    if not (isinstance(results, list) and len(results) == len(indices)):
        return False
    for record, index in zip(results, indices, strict=True):
        if not (isinstance(record, dict) and record.get("index") == index and isinstance(record.get("stable"), bool)
                and all(_is_number_or_none(record.get(name)) for name in (*METRICS[1:], "peak_current_a"))):
            return False
        if record["stable"] != all(record.get(name) is not None for name in METRICS[2:]):
            return False
    return True


def result_record(index: int, result: ScenarioResult) -> dict[str, Any]:
    """What a batch file keeps of one scenario's result."""
    return {"index": index, **outcome(result)}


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
        rows.append({"index": index, "sweep": point, **paper_record(_result_of(scenarios[index], record))})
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
    write_json(out / "results.json", payload, item_per_line=True)


# --- progress -----------------------------------------------------------------------------------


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
    compile_s: float | None = None  # of wall_time_s, about, compiling the loop (`Executor`); None: not said
    figures: tuple[Path, ...] = ()
    figure_notes: tuple[str, ...] = ()  # what the figures leave out, or why there are none
    already_complete: bool = False  # resumed with nothing left to run: no file but the figures asked for rewritten


class SweepInterrupted(Interrupted):
    """Ctrl-C during a sweep: every finished batch is on disk; outcome says how far it got."""

    def __init__(self, outcome: SweepOutcome) -> None:
        super().__init__(f"interrupted: {outcome.scenarios_done} of {outcome.scenarios_total} scenarios are in "
                         f"'{outcome.out}'; finish with: {resume_command(outcome.out)}")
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
    if resume and overwrite:
        raise SweepError("resume (--resume) finishes the sweep in the folder and overwrite (--overwrite) replaces "
                         "it: give one of them")
    if resume and not Path(out).is_dir():
        raise SweepError(f"no sweep to resume in '{out}': there is no such folder")
    progress = progress or NoProgress()
    wanted = figures if figures is not None and (figures.heatmaps or figures.lines) else None
    planned = None if resume else _new_plan(spec, executor=executor, batch_size=batch_size, figures=wanted)
    if planned is not None and draw:
        _check_figures(planned[0])
    existed = Path(out).exists()
    with OutputFolder.open(out) as output:
        folder = RunFolder(output.path)
        if planned is None:
            plan, scenarios = _resumed(output, folder, spec, workers=executor.workers, figures=wanted, draw=draw)
            if folder.complete(plan):
                return _already_complete(folder, plan, draw=draw and wanted is not None)
            return _run(folder, plan, scenarios, executor=executor, progress=progress, draw=draw)
        plan, scenarios = planned
        hint = ("add --resume to finish it, or --overwrite to replace it" if output.holds_sweep()
                else "add --overwrite to replace it, or choose another --out")
        output.claim(replace=overwrite, hint=hint)
        folder.start(plan)
        try:
            return _run(folder, plan, scenarios, executor=executor, progress=progress, draw=draw)
        except Exception as error:
            # A sweep that failed before any batch finished leaves nothing; Ctrl-C and a dead worker (say the
            # out-of-memory killer) leave it to --resume, as their messages say.
            if not isinstance(error, Interrupted | SweepWorkerDied) and not folder.finished(plan):
                output.clear()
                if not existed and not any(output.path.iterdir()):
                    output.path.rmdir()
            raise


def _new_plan(spec: SweepSpec | None, *, executor: Executor, batch_size: int,
              figures: FigureSpec | None) -> tuple[Plan, list[Any]]:
    """The plan and scenarios of a new sweep, checked against the machine's limits (no file touched)."""
    if spec is None:
        raise SweepError("no sweep given: pass a TOML file and/or --param options")
    points = spec.points()
    scenarios = scenarios_of(points)
    batches = [b.indices for b in plan_batches(scenarios, batch_size=batch_size, workers=executor.workers)]
    _check_size(scenarios, batches, executor.workers)
    _check_engine(scenarios)
    return Plan(points=points, batches=batches, figures=figures or spec.figures), scenarios


def _check_engine(scenarios: Sequence[Any]) -> None:
    """Refuse, before any file is written, controllers and disturbances the compiled engine cannot run when it is
    insisted on (AFC_MUJOCO_ENGINE=compiled, `afc-mujoco --engine compiled`: every batch would fail)."""
    if engine() != "compiled":
        return
    missing = list(dict.fromkeys(s.controller_name for s in scenarios if not s.controller_class.has_compiled_form()))
    if missing:
        names, many = ", ".join(f"'{name}'" for name in missing), len(missing) > 1
        raise SweepError(f"the compiled engine cannot run the controller{'s' * many} {names}: no compiled form (a "
                         f"LawController has one); --engine auto runs {'them' if many else 'it'} on the numpy path")
    applied = list(dict.fromkeys(d.name for s in scenarios for d in s.disturbances
                                 if d.applier is not None and not d.applier.has_compiled_form()))
    if applied:
        names, many = ", ".join(f"'{name}'" for name in applied), len(applied) > 1
        raise SweepError(f"the compiled engine cannot run the disturbance{'s' * many} {names}: an applier that acts "
                         f"every step without a compiled form (its `compiled` method); --engine auto runs "
                         f"{'them' if many else 'it'} on the numpy path")


def _check_figures(plan: Plan) -> None:
    """Refuse figures asked for that the plan's scenarios cannot make, before any of them runs."""
    from afc_mujoco.sweep.figures import FigureError, check_figures

    try:
        check_figures(plan.figures, plan.points)
    except FigureError as error:
        raise SweepError(f"the figure asked for cannot be drawn: {error}") from None


def _resumed(output: OutputFolder, folder: RunFolder, spec: SweepSpec | None, *, workers: int,
             figures: FigureSpec | None, draw: bool) -> tuple[Plan, list[Any]]:
    """The plan and scenarios of the sweep in the (locked) folder, with new figures if given (checked if draw)."""
    output.check_in_the_way()
    plan = folder.load_plan()
    if spec is not None and fingerprint(spec.points()) != plan.fingerprint:
        raise SweepError(f"'{folder.path}' holds a different sweep than the one given: drop the parameters to "
                         "resume it as it was, or choose another --out")
    scenarios = scenarios_of(plan.points)
    _check_size(scenarios, plan.batches, workers)
    _check_engine(scenarios)
    if figures is not None:
        plan = dataclasses.replace(plan, figures=figures)
    if draw:
        _check_figures(plan)
    if figures is not None:
        write_json(folder.plan_file, plan.to_json(), item_per_line=True)
    return plan, scenarios


def _check_size(scenarios: Sequence[Any], batches: Sequence[Sequence[int]], workers: int) -> None:
    """Refuse a sweep whose batches, run `workers` at a time, need more memory than this machine allows."""
    check_sweep([(len(b), steps(scenarios[b[0]].simulation)) for b in batches if b], workers)


def _run(folder: RunFolder, plan: Plan, scenarios: list[Any], *, executor: Executor, progress: SweepProgress,
         draw: bool) -> SweepOutcome:
    """Run the plan's missing batches, keeping each as it finishes; then the results files and figures."""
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

    progress.start(arm_steps=sum(b.arm_steps for b in batches),
                   arm_steps_done=sum(b.arm_steps for b in batches if b.batch_id in finished),
                   scenarios=len(plan.points), scenarios_done=len(records), batches=len(batches),
                   batches_done=len(finished), executor=executor.name, workers=executor.workers)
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


def _compile_s(executor: Executor) -> float | None:
    """What the executor says its processes spent compiling in its last run (an executor of one's own may not)."""
    said = getattr(executor, "compile_s", None)
    return float(said) if isinstance(said, int | float) and not isinstance(said, bool) else None


def _draw(out: Path, plan: Plan) -> tuple[tuple[Path, ...], tuple[str, ...]]:
    """The plan's figures of the complete results in out: their paths, and what they leave out or why none."""
    from afc_mujoco.sweep.figures import FigureError, draw_sweep_figures

    try:
        drawn = draw_sweep_figures(out / "results.json", plan.figures, out / "figures")
    except FigureError as error:
        return (), (f"no figures: {error}",)
    return tuple(drawn.paths), tuple(drawn.notes)


def _already_complete(folder: RunFolder, plan: Plan, *, draw: bool) -> SweepOutcome:
    """A resumed sweep with nothing left to run: its results and timings stay as they are; draw: the figures."""
    records = [record for batch in folder.finished(plan).values() for record in batch]
    figure_paths, notes = _draw(folder.path, plan) if draw else ((), ())
    return SweepOutcome(
        out=folder.path, complete=True, scenarios_total=len(plan.points), scenarios_done=len(records),
        scenarios_stable=sum(1 for r in records if r["stable"]), batches_total=len(plan.batches), batches_run=0,
        arm_steps_run=0, wall_time_s=0.0, figures=figure_paths, figure_notes=notes, already_complete=True)


def _finish(folder: RunFolder, plan: Plan, scenarios: Sequence[Any], records: dict[int, dict[str, Any]],
            ran: list[Batch], batches_total: int, wall_time_s: float, executor: Executor, *,
            draw: bool) -> SweepOutcome:
    """Write the results (complete or not), the marker, the figures and timings.json."""
    out = folder.path
    write_results(out, plan, scenarios, records)
    complete = len(records) == len(plan.points)
    figure_paths: tuple[Path, ...] = ()
    notes: tuple[str, ...] = ()
    if complete:
        folder.marker.unlink(missing_ok=True)
        if draw:
            figure_paths, notes = _draw(out, plan)
    else:
        folder.mark_incomplete()
    arm_steps = sum(b.arm_steps for b in ran)
    compile_s = _compile_s(executor)
    write_json(out / "timings.json", {
        "wall_time_s": wall_time_s,
        "compile_s": compile_s,
        "batches_run": len(ran),
        "scenarios_run": sum(len(b.indices) for b in ran),
        "arm_steps_run": arm_steps,
        "arm_steps_per_s": arm_steps_per_s(arm_steps, wall_time_s, compile_s),
        "executor": executor.name,
        "workers": executor.workers,
    })
    return SweepOutcome(
        out=out, complete=complete, scenarios_total=len(plan.points), scenarios_done=len(records),
        scenarios_stable=sum(1 for r in records.values() if r["stable"]), batches_total=batches_total,
        batches_run=len(ran), arm_steps_run=arm_steps, wall_time_s=wall_time_s, compile_s=compile_s,
        figures=figure_paths,
        figure_notes=notes,
    )


