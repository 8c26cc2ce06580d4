"""Figures for reports: the paper's Figs. 6-13 redrawn from a run's results.json and recording.rrd.

Per disturbance, `path_{d}.png` draws the end point's path in the plane of the recording's 2D
views (`plane.Plane`, its axes named on the figure's; desired, AFC, PD, with a zoomed inset
where a stable case's path parts most, unless the paths part too far for a zoom to magnify) and `track_error_{d}.png` the track error over time,
AFC against PD. `overview.png` puts them all on one page (paths above, errors below, one column
per disturbance) and `table.md` is the table of mean, RMS and maximum errors against Table 1.

Plotting needs matplotlib, the optional extra `plot` (`pip install 'afc-mujoco[plot]'`); it is
imported only here and only when a figure is drawn, with the Agg renderer (no display needed).
Without it, `write_report` still writes table.md and says why the figures are missing. Before
writing, it removes the files an earlier report left in the same folder (`REPORT_FILES`), so that
figures of another run never stay beside this one's.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from afc_mujoco.arms.arm import default_arm
from afc_mujoco.controllers import CONTROLLERS
from afc_mujoco.errors import AfcMujocoError
from afc_mujoco.outputs import REPORT_AT_TOP, RUN_FILES
from afc_mujoco.recording.entities import RECORDING_FILE, REFERENCE
from afc_mujoco.recording.reader import RecordingContents, read_recording
from afc_mujoco.results import OutputError, prepare_output_dir, record_rows, write_atomic
from afc_mujoco.sensors.settings import ActuatorSettings, SensorSettings
from afc_mujoco.sim.scenario import SimulationSettings

RESULTS_FILE = "results.json"
TABLE_FILE = "table.md"
REPORT_FILES = REPORT_AT_TOP  # the same names in its --to folder
DPI = 110
INSET_SIDE = 0.4  # the zoomed inset's side, of the axes' width and height
MIN_ZOOM = 3.0  # the least magnification an inset is drawn with
_METRICS = ("mean_error_m", "rms_error_m", "max_error_m", "diverged_at_s")  # what a run measured (not what it is compared with)


class ReportError(AfcMujocoError, ValueError):
    """A report cannot be made from the given folder (missing files, a missing extra, a mismatch)."""


@dataclass(frozen=True)
class Case:
    """One scenario of a run as the figures need it: the JSON record and its recorded series."""

    record: dict[str, Any]
    time_s: np.ndarray  # (k,) [s]
    error_mm: np.ndarray  # (k,) [mm]
    desired_m: np.ndarray  # (k, 2) [m] in the plane
    actual_m: np.ndarray  # (k, 2) [m] in the plane
    plane_names: tuple[str, str]  # the plane's axes, e.g. ('x', 'y')

    @property
    def controller(self) -> str:
        return str(self.record["controller"])

    @property
    def column(self) -> str:
        """The disturbance segment of the case's entity path."""
        return str(self.record["disturbance"]).replace("+", "_")


@dataclass(frozen=True)
class Report:
    """What `write_report` wrote, and why there are no figures when there are none (else None)."""

    written: list[Path]
    figures_missing: str | None = None


def write_report(results_dir: Path, out_dir: Path) -> Report:
    """Read results_dir/results.json and results_dir/recording.rrd; write table.md and the figures.

    Raise ReportError when a file is missing or of the wrong shape, or the recording is not the
    one of results.json; OutputError when out_dir cannot be written. Without matplotlib, only
    table.md is written and figures_missing says so.
    """
    cases = load_cases(results_dir)
    _refuse_another_runs_folder(Path(out_dir), results_dir)
    out_dir = prepare_output_dir(out_dir)
    for pattern in REPORT_FILES:
        for old in out_dir.glob(pattern):
            _remove(old)
    table_path = out_dir / TABLE_FILE
    held = held_settings([c.record for c in cases])
    table = markdown_table([c.record for c in cases]) + (f"\nEvery case: {held}.\n" if held else "")
    write_atomic(table_path, lambda file: file.write(table))
    try:
        figure_class = _matplotlib_figure()
    except ReportError as error:
        return Report(written=[table_path], figures_missing=str(error))
    columns = list(dict.fromkeys(c.column for c in cases))
    written = []
    for column in columns:
        group = [c for c in cases if c.column == column]
        fig = figure_class(figsize=(5.2, 5.0), layout="constrained")
        draw_path(fig.add_subplot(), group)
        written.append(_save(fig, out_dir / f"path_{column}.png"))
        fig = figure_class(figsize=(6.4, 3.4), layout="constrained")
        draw_error(fig.add_subplot(), group)
        written.append(_save(fig, out_dir / f"track_error_{column}.png"))
    fig = figure_class(figsize=(3.6 * len(columns) + 0.4, 6.8), layout="constrained")
    axes = fig.subplots(2, len(columns), squeeze=False, height_ratios=[1.25, 1.0])
    for i, column in enumerate(columns):
        group = [c for c in cases if c.column == column]
        draw_path(axes[0, i], group, inset=True, compact=True)
        draw_error(axes[1, i], group, compact=True)
    labels = " vs ".join(dict.fromkeys(_controller_label(c.controller) for c in cases))
    title = (f"{labels}: end-point path (top) and track error (bottom) per disturbance" if len(columns) > 1
             else "End-point path (top) and track error (bottom)")
    fig.suptitle(title + (f"\n{held}" if held else ""), wrap=True)
    written.append(_save(fig, out_dir / "overview.png"))
    return Report(written=[*written, table_path])


def _remove(path: Path) -> None:
    try:
        path.unlink()
    except OSError as error:
        raise OutputError(f"cannot replace the report in '{path.parent}': {error.strerror or error}: '{path}'") from None


def _refuse_another_runs_folder(out_dir: Path, results_dir: Path) -> None:
    """ReportError if out_dir is the folder of another run (its figures would sit beside that run's results)."""
    if out_dir.resolve() == results_dir.resolve():
        return
    for name in RUN_FILES:
        if (out_dir / name).exists():
            raise ReportError(f"'{out_dir}' holds another run ({name}): give --to a folder of its own, or leave "
                              f"it out ('{results_dir / 'figures'}')")


def load_cases(results_dir: Path) -> list[Case]:
    """The cases of results.json with their series from recording.rrd, checked to belong together."""
    if results_dir.is_file():
        raise ReportError(f"'{results_dir}' is a file: give the folder of a run ('{results_dir.parent}')")
    results_path, recording_path = results_dir / RESULTS_FILE, results_dir / RECORDING_FILE
    if not results_path.is_file():
        raise ReportError(f"no {RESULTS_FILE} in '{results_dir}'")
    try:
        data = json.loads(results_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        raise ReportError(f"cannot read '{results_path}': {error}") from None
    records = case_records(data, results_path)  # a sweep's results.json is refused here, before its missing recording
    if not recording_path.is_file():
        raise ReportError(f"no {RECORDING_FILE} in '{results_dir}' (run `afc-mujoco bench` or `run` without --no-record)")
    try:
        recording = read_recording(recording_path)
    except OutputError as error:
        raise ReportError(str(error)) from None
    recorded = {root for root, info in recording.info.items() if "parameters_json" in info}
    if recorded != {_root(record) for record in records}:
        raise ReportError(f"'{recording_path}' does not hold the run of {RESULTS_FILE} (it records other cases)")
    return [_case(record, recording, recording_path) for record in records]


def case_records(data: Any, path: Path) -> list[dict[str, Any]]:
    """The case records of a bench's or run's results.json; ReportError if it has another shape."""
    if isinstance(data, dict) and "cases" not in data and "scenarios" in data:
        raise ReportError(f"'{path}' holds a sweep's results: a sweep draws its own figures into its figures/")
    records = data.get("cases") if isinstance(data, dict) else None
    if not isinstance(records, list) or not records:
        raise ReportError(f"'{path}' is not a results.json of bench or run: it has no list of cases")
    for index, record in enumerate(records):
        if not _is_case(record):
            raise ReportError(f"'{path}': case {index} is not a case record of bench or run "
                              "(controller, disturbance, parameters and metrics)")
    return records


def _is_case(record: Any) -> bool:
    if not (isinstance(record, dict) and isinstance(record.get("controller"), str)
            and isinstance(record.get("disturbance"), str) and isinstance(record.get("parameters"), dict)
            and isinstance(record["parameters"].get("disturbances"), dict)):
        return False
    if not all(name in record and _number_or_none(record[name]) for name in _METRICS):
        return False
    if not _number_or_none(record.get("peak_current_a")):  # older results.json have none
        return False
    if record["mean_error_m"] is None:
        return record["diverged_at_s"] is not None
    return record["rms_error_m"] is not None and record["max_error_m"] is not None


def _number_or_none(value: Any) -> bool:
    return value is None or (isinstance(value, int | float) and not isinstance(value, bool))


def _root(record: dict[str, Any]) -> str:
    """The entity path of a case record (as `entities.case_path` names its scenario)."""
    return f"/{record['controller']}/{str(record['disturbance']).replace('+', '_')}"


def _case(record: dict[str, Any], recording: RecordingContents, path: Path) -> Case:
    root = _root(record)
    info = recording.info.get(root)
    stale = ReportError(f"'{path}' does not hold the run of {RESULTS_FILE} ({root} differs or is missing)")
    if info is None or json.loads(info.get("parameters_json", "null")) != record["parameters"]:
        raise stale
    if info.get("mean_error_m") != record["mean_error_m"]:
        raise stale
    series = recording.series.get(f"{root}/track_error_mm")
    desired, actual = recording.paths_m.get(f"{REFERENCE}/plane/desired"), recording.paths_m.get(f"{root}/plane/actual")
    names = recording.arm.get("plane_names")
    if series is None or desired is None or actual is None or names is None or len(names) != 2:
        raise stale
    return Case(record=record, time_s=series.time_s, error_mm=series.values[:, 0], desired_m=desired,
                actual_m=actual, plane_names=(str(names[0]), str(names[1])))


# --- drawing ---------------------------------------------------------------------------------------

def _color(controller: str) -> tuple[float, float, float]:
    """The controller's own colour; black for a user's controller this process has not loaded."""
    r, g, b = CONTROLLERS.get(controller).color if controller in CONTROLLERS.names() else (0, 0, 0)
    return (r / 255, g / 255, b / 255)


def _controller_label(name: str) -> str:
    """The controller's own label; its name for a user's controller this process has not loaded."""
    return CONTROLLERS.get(name).label if name in CONTROLLERS.names() else name


def _label(case: Case) -> str:
    mean = case.record["mean_error_m"]
    verdict = f"mean {mean * 1e3:.3f} mm" if mean is not None else f"unstable at {case.record['diverged_at_s']} s"
    return f"{_controller_label(case.controller)} ({verdict})"


def disturbance_title(record: dict[str, Any]) -> str:
    """A readable name of a case's disturbances, with their parameters."""
    parts = []
    for kind, p in sorted(record["parameters"]["disturbances"].items()):
        if kind == "torque":
            torque = p["torque_nm"]
            same = len(set(torque)) == 1
            parts.append(f"Td = {torque[0]:g} N·m" if same else f"Td = ({', '.join(f'{t:g}' for t in torque)}) N·m")
        elif kind == "harmonic":
            parts.append(f"F = {p['amplitude_n']:g} sin {p['frequency_rad_s']:g}t N")
        elif kind == "spring":
            parts.append(f"spring k = {p['stiffness_n_per_m']:g} N/m")
        else:
            parts.append(kind)
    return ", ".join(parts) or "no disturbance"


def draw_path(ax: Any, cases: list[Case], *, inset: bool = True, compact: bool = False) -> None:
    """Desired and actual end-point paths in the plane [m] (its axes named as the recording names them),
    with a zoom where they part most."""
    desired = cases[0].desired_m
    ax.plot(desired[:, 0], desired[:, 1], color="0.55", lw=4.0, alpha=0.45, label="desired",
            solid_capstyle="round")
    for case in cases:
        ax.plot(case.actual_m[:, 0], case.actual_m[:, 1], color=_color(case.controller), lw=1.0,
                label=_label(case))
    ax.set_aspect("equal", adjustable="box")
    u, v = cases[0].plane_names
    ax.set_xlabel(f"{u} [m]")
    ax.set_ylabel(f"{v} [m]")
    ax.set_title(f"path: {disturbance_title(cases[0].record)}", fontsize=10 if compact else 11)
    ax.legend(loc="upper center", fontsize=7 if compact else 8, framealpha=0.9)
    ax.grid(alpha=0.3)
    centre = 0.5 * (desired.min(axis=0) + desired.max(axis=0))
    radius = 0.5 * float(np.max(desired.max(axis=0) - desired.min(axis=0)))
    span = 1.35 * radius
    ax.set_xlim(centre[0] - span, centre[0] + span)
    ax.set_ylim(centre[1] - span, centre[1] + 2.0 * radius)  # room for the legend above the path
    if inset:
        _zoom(ax, cases, compact=compact)


def _zoom(ax: Any, cases: list[Case], *, compact: bool) -> None:
    """An inset around the sample where some stable case's path is farthest from the desired one;
    none where no case is stable, or where the zoomed square would magnify less than MIN_ZOOM times
    or not lie inside the axes (a path that parts by centimetres reads on the plot itself)."""
    stable = [case for case in cases if case.record["diverged_at_s"] is None]  # one that diverged shows as it is
    if not stable:
        return
    worst, index = 0.0, 0
    for case in stable:
        n = min(len(case.actual_m), len(case.desired_m))
        distance = np.linalg.norm(case.actual_m[:n] - case.desired_m[:n], axis=1)
        if distance.size and float(distance.max()) > worst:
            worst, index = float(distance.max()), int(distance.argmax())
    half = max(1.5 * worst, 5e-4)  # [m]
    cx, cy = cases[0].desired_m[index]
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    if (INSET_SIDE * (x1 - x0) < MIN_ZOOM * 2 * half
            or not (x0 < cx - half and cx + half < x1 and y0 < cy - half and cy + half < y1)):
        return
    box = ax.inset_axes([0.5 - INSET_SIDE / 2, 0.2, INSET_SIDE, INSET_SIDE])
    desired = cases[0].desired_m
    box.plot(desired[:, 0], desired[:, 1], color="0.55", lw=5.0, alpha=0.45)
    for case in cases:
        box.plot(case.actual_m[:, 0], case.actual_m[:, 1], color=_color(case.controller), lw=1.2)
    box.set_xlim(cx - half, cx + half)
    box.set_ylim(cy - half, cy + half)
    box.set_aspect("equal")
    box.tick_params(labelsize=6, length=2)
    box.locator_params(nbins=3)
    box.set_title(f"zoom: {2 * half * 1e3:.1f} mm wide", fontsize=6 if compact else 7, pad=2)
    ax.indicate_inset_zoom(box, edgecolor="0.3")


def draw_error(ax: Any, cases: list[Case], *, compact: bool = False) -> None:
    """Track error over time [mm], AFC against PD."""
    for case in cases:
        ax.plot(case.time_s, case.error_mm, color=_color(case.controller), lw=0.9, label=_label(case))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("track error [mm]")
    ax.set_title(f"track error: {disturbance_title(cases[0].record)}", fontsize=10 if compact else 11)
    ax.set_xlim(0.0, max(_duration_s(case) for case in cases))  # the whole run, not one diverged case's part
    errors = np.concatenate([np.asarray(case.error_mm, dtype=float).ravel() for case in cases])
    errors = errors[np.isfinite(errors)]
    if errors.size and errors.max() > 0:  # room above the curves for the legend (it hid PD's last peaks)
        ax.set_ylim(0.0, 1.35 * float(errors.max()))
    else:
        ax.set_ylim(bottom=0.0)
    ax.legend(loc="upper right", fontsize=7 if compact else 8, framealpha=0.9)
    ax.grid(alpha=0.3)


def _duration_s(case: Case) -> float:
    """The simulated time of a case [s] (its series end earlier where it diverged)."""
    return float(case.record["parameters"]["simulation"]["duration_s"])


def held_settings(records: list[dict[str, Any]]) -> str:
    """The settings every case shares away from the paper's experiment (the arm, the step, integrator and duration,
    the sensors and the drive), as 'sensors.angle=encoder, actuator.kt_error=-0.1'; '' where there are none (a
    figure of a lab arm's run then says it is one)."""
    paper = {"arm": default_arm().name, **{f"simulation.{k}": v for k, v in SimulationSettings().values().items()},
             **{f"sensors.{k}": v for k, v in SensorSettings().values().items() if k != "seed"},
             **{f"actuator.{k}": v for k, v in ActuatorSettings().values().items()}}
    shared = []
    for name, default in paper.items():
        values = {json.dumps(_setting(r, name)) for r in records}
        if len(values) == 1 and json.dumps(_setting(records[0], name)) != json.dumps(default):  # tuples as lists
            value = _setting(records[0], name)
            shared.append(f"{name.removeprefix('simulation.')}={f'{value:.6g}' if isinstance(value, float) else value}")
    return ", ".join(shared)


def _setting(record: dict[str, Any], name: str) -> Any:
    """A case's setting by dotted name ('sensors.angle', 'arm': the arm's name) from its results.json record."""
    parameters = record["parameters"]
    if name == "arm":
        return parameters["arm"]["name"]
    group, key = name.split(".", 1)
    return parameters[group][key]


def markdown_table(records: list[dict[str, Any]]) -> str:
    """The run's table (as `bench` prints it) in Markdown."""
    rows = record_rows(records)
    header = list(rows[0])
    right = [column not in ("controller", "disturbance", "verdict") for column in header]
    lines = ["| " + " | ".join(header) + " |",
             "|" + "|".join("---:" if r else "---" for r in right) + "|"]
    lines += ["| " + " | ".join(row.values()) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _save(fig: Any, path: Path) -> Path:
    write_atomic(path, lambda file: fig.savefig(file, format="png", dpi=DPI), binary=True)
    return path


def _matplotlib_figure() -> Any:
    """matplotlib's Figure class (drawn with Agg, no pyplot), or a one-line ReportError."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise ReportError("figures need matplotlib: pip install 'afc-mujoco[plot]'") from None
    return Figure
