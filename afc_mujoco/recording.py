"""Rerun recordings (.rrd) of a run: every series as whole columns, and a layout like the paper's figures.

One file holds every scenario of a run (`bench`: all eight cases), so AFC and PD share one
timeline and the views can overlay them. The scenarios of a file share one path and one
simulation setting, so the reference they all follow is logged once, under `/reference`:

| entity                        | archetype           | samples                  | what |
| ----------------------------- | ------------------- | ------------------------ | ---- |
| `/reference/plane`            | Transform3D         | static                   | y-flip, so the 2D views show the plane with y up |
| `/reference/plane/desired`    | LineStrips2D        | static                   | desired end-point path [m] |
| `/reference/joints/angle_rad` | Scalars (2)         | t_0 … t_n                | desired shoulder, elbow angle [rad] |

Each scenario lives under `/{controller}/{disturbance}` (`disturbance` is the scenario's
disturbance name with `+` written as `_`, e.g. `spring_torque`):

| entity (under the case)       | archetype           | samples                  | what |
| ----------------------------- | ------------------- | ------------------------ | ---- |
| `info`                        | TextDocument, AnyValues | static               | parameters (JSON), verdict and metrics [m] |
| `plane`                       | Transform3D         | static                   | y-flip, as above |
| `plane/actual`                | LineStrips2D        | static                   | actual end-point path [m] |
| `plane/arm`                   | LineStrips2D        | ARM_RATE_HZ              | base - elbow - end point [m] |
| `track_error_mm`              | Scalars             | t_0 … t_n                | end-point track error [mm] (t_0: the start, not in the metrics) |
| `joints/angle_rad`            | Scalars (2)         | t_0 … t_n                | shoulder, elbow angle [rad] |
| `joints/error_rad`            | Scalars (2)         | t_0 … t_n                | desired − actual angle [rad] |
| `joints/current_a`            | Scalars (2)         | t_0 … t_{n-1}            | motor current [A], held over each step |
| `joints/torque_nm`            | Scalars (2)         | t_0 … t_{n-1}            | joint torque measured during each step [N m] |
| `disturbance/true_nm`         | Scalars (2)         | t_0 … t_{n-1}            | Td = T + Jᵀ F of the applied disturbances [N m] |
| `disturbance/estimate_nm`     | Scalars (2)         | t_0 … t_{n-1}            | AFC only: −Td*, its estimate of Td [N m] (see below) |
| `inertia/estimate_kgm2`       | Scalars (2)         | t_0 … t_{n-1}            | AFC only: IN = c·diag(H) at the measured angles [kg m^2] |
| `inertia/diag_h_kgm2`         | Scalars (2)         | t_0 … t_{n-1}            | AFC only: diag(H) of the simulated arm [kg m^2] |

AFC's Td* = Tq − IN·θ̈ is the torque it adds to cancel the disturbance: with this project's
sign (a disturbance adds to the motor torque, H θ̈ + C = Tq + Td) it estimates −Td, so the
recording logs −Td* to lay the estimate over the truth. Td* of step k is computed at t_k from
the torque and acceleration measured over step k−1, so it lags Td by one step.

The timeline is `sim_time` (simulated time, a duration). A scenario that diverged is logged up
to its last state before the divergence (`diverged_at_s` in its `info`), not frozen afterwards.
The recording's property `run` holds the command and the versions. The default blueprint is
stored in the file and made active.
Files are written under a temporary name in the same folder and renamed into place, so a
failure or an interruption never leaves a file under the final name.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import sys
import warnings
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from afc_mujoco.disturbances import DisturbanceSet
from afc_mujoco.inertia import MujocoInertiaDiagonal
from afc_mujoco.kinematics import TwoLinkKinematics
from afc_mujoco.model import ArmVariant, build_batch, load_arm_model
from afc_mujoco.paper import DISTURBANCE_CASES
from afc_mujoco.results import OutputError, case_record, create_temporary, versions
from afc_mujoco.scenario import Scenario
from afc_mujoco.simulation import ScenarioResult, Traces

RECORDING_FILE = "recording.rrd"
APPLICATION_ID = "afc_mujoco"
TIMELINE = "sim_time"
ARM_RATE_HZ = 50.0
CONTROLLER_COLORS = {"afc": (31, 119, 180), "pd": (214, 39, 40)}  # blue, red: shoulder and paths
ELBOW_COLORS = {"afc": (120, 175, 225), "pd": (240, 140, 130)}  # lighter tints: elbow
TRUTH_COLORS = ((90, 90, 90), (175, 175, 175))  # shoulder, elbow of what only the simulation knows
DESIRED_COLOR = (110, 110, 110)
# Every scalar entity of a case: path under the case -> (legend names, controller-only). "{C}" is the
# controller (AFC, PD), so that legends stay clear where views overlay AFC and PD.
SCALAR_ENTITIES: dict[str, tuple[tuple[str, ...], str | None]] = {
    "track_error_mm": (("{C} track error",), None),
    "joints/angle_rad": (("{C} shoulder", "{C} elbow"), None),
    "joints/error_rad": (("{C} shoulder", "{C} elbow"), None),
    "joints/current_a": (("{C} shoulder", "{C} elbow"), None),
    "joints/torque_nm": (("{C} shoulder", "{C} elbow"), None),
    "disturbance/true_nm": (("Td shoulder (true)", "Td elbow (true)"), None),
    "disturbance/estimate_nm": (("−Td* shoulder (AFC)", "−Td* elbow (AFC)"), "afc"),
    "inertia/estimate_kgm2": (("IN shoulder", "IN elbow"), "afc"),
    "inertia/diag_h_kgm2": (("H11 (true)", "H22 (true)"), "afc"),
}
TRUTHS = {"disturbance/true_nm", "inertia/diag_h_kgm2", "reference"}  # drawn wide, in grey
STATIC_ENTITIES = ("info", "plane", "plane/actual")
REFERENCE = "/reference"
REFERENCE_PATHS = (f"{REFERENCE}/plane", f"{REFERENCE}/plane/desired", f"{REFERENCE}/joints/angle_rad")


def case_path(scenario: Scenario) -> str:
    """Entity path of a scenario: `/{controller}/{disturbance}`, '+' in the name written as '_'."""
    return f"/{scenario.controller_name}/{scenario.disturbance_name.replace('+', '_')}"


def documented_paths(scenario: Scenario) -> list[str]:
    """Every entity path a recording holds for this scenario (the table in the module docstring)."""
    root = case_path(scenario)
    paths = [f"{root}/{p}" for p in (*STATIC_ENTITIES, "plane/arm")]
    paths += [f"{root}/{p}" for p, (_, only) in SCALAR_ENTITIES.items()
              if only is None or only == scenario.controller_name]
    return paths


# --- derived series: only a simulation knows them -------------------------------------------------

def true_disturbance(scenario: Scenario, traces: Traces, kinematics: TwoLinkKinematics) -> np.ndarray:
    """Td (n, 2) [N m] at the joints during each step: constant torque + Jᵀ (harmonic + spring force).

    Evaluated at t_0 … t_{n-1} and the angles at those instants, as the simulation holds the
    harmonic force over each step.
    """
    disturbances = DisturbanceSet([scenario.disturbances])
    n = len(traces.time_s) - 1
    if not disturbances.has_force and not disturbances.spring_stiffness.any():
        return np.broadcast_to(disturbances.joint_torque_nm[0], (n, 2))  # joint_torque's value, without Jᵀ·0
    q = np.ascontiguousarray(traces.q[:-1, None, :])  # (n, 1, 2)
    return disturbances.joint_torque(kinematics, q, traces.time_s[:-1])[:, 0]


def plant_inertia_diagonal(scenario: Scenario, q: np.ndarray) -> np.ndarray:
    """diag(H(q)) (n, 2) [kg m^2] of the simulated arm (the scenario's payload) at angles q (n, 2)."""
    return _InertiaDiagonalOfElbow.of(scenario.payload_mass_kg)(q)


@dataclass(frozen=True)
class _InertiaDiagonalOfElbow:
    """diag(H) of a planar two-link arm as MuJoCo computes it, vectorised over many poses.

    In a plane H does not depend on θ1, and H11(θ2) = a + b cos θ2 + c sin θ2, H22 constant: three
    `mj_fullM` evaluations fix a, b, c and H22 exactly. The fit is checked against MuJoCo at other
    poses when it is built, so a model that breaks the assumption fails loudly.
    """

    a: float
    b: float
    c: float
    h22: float

    @staticmethod
    @lru_cache(maxsize=8)
    def of(payload_mass_kg: float | None) -> _InertiaDiagonalOfElbow:
        model = load_arm_model()
        batch = build_batch([ArmVariant(payload_mass_kg=payload_mass_kg)],
                            timestep_s=model.opt.timestep, integrator=model.opt.integrator)
        inertia = MujocoInertiaDiagonal(batch)
        arm = np.arange(1)

        def diagonal(q1: float, q2: float) -> np.ndarray:
            return inertia(np.array([[q1, q2]]), arm)[0].copy()

        h0, h90, h180 = diagonal(0.0, 0.0), diagonal(0.0, math.pi / 2), diagonal(0.0, math.pi)
        a = 0.5 * (h0[0] + h180[0])
        fit = _InertiaDiagonalOfElbow(a=a, b=0.5 * (h0[0] - h180[0]), c=h90[0] - a, h22=h0[1])
        for q1, q2 in ((0.7, 0.3), (-2.1, 2.4), (1.9, -1.2)):
            if not np.allclose(fit(np.array([[q1, q2]]))[0], diagonal(q1, q2), rtol=1e-12, atol=1e-15):
                raise RuntimeError("the arm model is not a planar two-link arm: diag(H) fit fails")
        return fit

    def __call__(self, q: np.ndarray) -> np.ndarray:
        q2 = q[..., 1]
        h11 = self.a + self.b * np.cos(q2) + self.c * np.sin(q2)
        return np.stack([h11, np.full_like(h11, self.h22)], axis=-1)


# --- writing ---------------------------------------------------------------------------------------

def write_recording(path: Path, results: Sequence[ScenarioResult], *, command: str) -> Path:
    """Write the results' traces (simulated with keep_traces=True) and the default layout to path.

    command: the command that produced the run, stored as a property. Raise OutputError, with
    no file left under path nor beside it, when the file cannot be written.
    """
    import rerun as rr  # a heavy import (about 0.4 s): only when recording

    if not results or any(r.traces is None for r in results):
        raise ValueError("recording needs traces: simulate(..., keep_traces=True)")
    if len({(r.scenario.path, r.scenario.simulation) for r in results}) > 1:
        raise ValueError("one recording holds scenarios of one path and one simulation setting")
    temporary = create_temporary(path, "recording")
    rec = rr.RecordingStream(APPLICATION_ID)
    try:
        try:
            rec.save(temporary)
        except RuntimeError as error:
            raise OutputError(f"cannot write recording '{path}': {error}") from None
        rec.send_blueprint(blueprint([r.scenario for r in results]), make_active=True, make_default=True)
        rec.send_recording_name(f"afc-mujoco {command}")
        rec.send_property("run", rr.AnyValues(command=command, **versions()))
        kinematics = TwoLinkKinematics.from_model(load_arm_model())
        columns = _Columns(results[0].traces.time_s)  # type: ignore[union-attr]
        _log_reference(rec, results[0].traces, columns)
        for result in results:
            _log_case(rec, result, kinematics, columns)
        rec.disconnect()  # flushes and closes the file
        if temporary.stat().st_size == 0:
            raise OutputError(f"cannot write recording '{path}': nothing was written")
        try:
            os.replace(temporary, path)
        except OSError as error:
            raise OutputError(f"cannot write recording '{path}': {error.strerror or error}") from None
    except BaseException:
        rec.disconnect()
        temporary.unlink(missing_ok=True)
        raise
    return path


class _Columns:
    """Time columns and series styles shared by the cases of one file (built once, reused).

    time_s: the file's timeline t_0 … t_n [s]; every case's samples are a prefix of it.
    """

    def __init__(self, time_s: np.ndarray) -> None:
        self.time_s = time_s
        self.times: dict[tuple[int, int], Any] = {}
        self.styles: dict[tuple[str, str], Any] = {}

    def time(self, samples: int, stride: int = 1) -> Any:
        """The time column of the first `samples` instants, every `stride`-th."""
        import rerun as rr

        if (samples, stride) not in self.times:
            self.times[samples, stride] = rr.TimeColumn(TIMELINE, duration=self.time_s[:samples:stride])
        return self.times[samples, stride]

    def style(self, name: str, controller: str) -> Any:
        import rerun as rr

        if (name, controller) not in self.styles:
            names, _ = SCALAR_ENTITIES.get(name, (("shoulder desired", "elbow desired"), None))
            if name == "track_error_mm":
                colors, widths = [CONTROLLER_COLORS[controller]], [1.5]
            elif name in TRUTHS:
                colors, widths = list(TRUTH_COLORS), [3.5, 3.5]
            else:
                colors, widths = [CONTROLLER_COLORS[controller], ELBOW_COLORS[controller]], [1.2, 1.2]
            legend = [n.replace("{C}", controller.upper()) for n in names]
            self.styles[name, controller] = rr.SeriesLines(names=legend, colors=colors, widths=widths)
        return self.styles[name, controller]


def _log_reference(rec: Any, traces: Traces | None, columns: _Columns) -> None:
    """The desired path and joint angles every scenario of the file follows."""
    import rerun as rr

    assert traces is not None
    rec.log(f"{REFERENCE}/plane", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True, strict=True)
    rec.log(f"{REFERENCE}/plane/desired", rr.LineStrips2D([traces.end_point_desired], colors=[DESIRED_COLOR],
                                                          radii=rr.Radius.ui_points(2.5), labels=["desired"]),
            static=True, strict=True)
    rec.log(f"{REFERENCE}/joints/angle_rad", columns.style("reference", ""), static=True, strict=True)
    rec.send_columns(f"{REFERENCE}/joints/angle_rad", indexes=[columns.time(len(traces.time_s))],
                     columns=rr.Scalars.columns(scalars=traces.q_desired), strict=True)


def _log_case(rec: Any, result: ScenarioResult, kinematics: TwoLinkKinematics, columns: _Columns) -> None:
    import rerun as rr

    scenario, traces = result.scenario, _simulated_part(result)
    root = case_path(scenario)
    controller = scenario.controller_name
    color = CONTROLLER_COLORS[controller]
    record = case_record(result)
    rec.log(f"{root}/info", rr.TextDocument(_info_markdown(record), media_type="text/markdown"),
            rr.AnyValues(**_info_values(record)), static=True, strict=True)

    # The plane: static paths (the paper's figure) and the arm animated at ARM_RATE_HZ.
    rec.log(f"{root}/plane", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True, strict=True)
    actual = rr.LineStrips2D([traces.end_point], colors=[color], radii=rr.Radius.ui_points(0.75),
                             labels=[controller.upper()])
    rec.log(f"{root}/plane/actual", actual, static=True, strict=True)
    time = traces.time_s
    stride = max(1, round(1.0 / (ARM_RATE_HZ * scenario.simulation.timestep_s)))
    q, end_point = traces.q[::stride], traces.end_point[::stride]
    arm = np.stack([np.broadcast_to(np.asarray(kinematics.base), q.shape), kinematics.elbow(q), end_point],
                   axis=1)  # (frames, 3, 2)
    rec.log(f"{root}/plane/arm", rr.LineStrips2D.from_fields(colors=[color], radii=rr.Radius.ui_points(2.0)),
            static=True, strict=True)
    rec.send_columns(f"{root}/plane/arm", indexes=[columns.time(len(time), stride)],
                     columns=rr.LineStrips2D.columns(strips=arm), strict=True)

    state, steps = columns.time(len(time)), columns.time(len(time) - 1)
    series: dict[str, tuple[Any, np.ndarray]] = {
        "track_error_mm": (state, traces.error_m * 1e3),
        "joints/angle_rad": (state, traces.q),
        "joints/error_rad": (state, traces.q_desired - traces.q),
        "joints/current_a": (steps, traces.current_a),
        "joints/torque_nm": (steps, traces.torque_measured_nm),
        "disturbance/true_nm": (steps, true_disturbance(scenario, traces, kinematics)),
    }
    if traces.disturbance_estimate_nm is not None and traces.inertia_estimate is not None:
        series["disturbance/estimate_nm"] = (steps, -traces.disturbance_estimate_nm)
        series["inertia/estimate_kgm2"] = (steps, traces.inertia_estimate)
        series["inertia/diag_h_kgm2"] = (steps, plant_inertia_diagonal(scenario, traces.q[:-1]))
    for name, (index, values) in series.items():
        if len(values) == 0:  # diverged at the first step: nothing but the start state
            continue
        entity = f"{root}/{name}"
        rec.log(entity, columns.style(name, controller), static=True, strict=True)
        rec.send_columns(entity, indexes=[index], columns=rr.Scalars.columns(scalars=values), strict=True)


def _simulated_part(result: ScenarioResult) -> Traces:
    """The traces up to the last state before a divergence (all of them for a stable scenario).

    A diverged arm is frozen at rest with zero error; logging that would look like tracking.
    """
    traces = result.traces
    assert traces is not None
    if result.stable or result.diverged_at_s is None:
        return traces
    keep = max(1, round(result.diverged_at_s / result.scenario.simulation.timestep_s))  # states t_0 … t_{keep-1}
    cut = {name: getattr(traces, name)[:keep] for name in
           ("time_s", "q", "qd", "q_desired", "end_point", "end_point_desired", "error_m")}
    cut |= {name: None if getattr(traces, name) is None else getattr(traces, name)[: keep - 1] for name in
            ("current_a", "torque_measured_nm", "disturbance_estimate_nm", "inertia_estimate")}
    return dataclasses.replace(traces, **cut)


def _info_values(record: dict[str, Any]) -> dict[str, Any]:
    values = {k: v for k, v in record.items() if k != "parameters" and v is not None}
    values["parameters_json"] = json.dumps(record["parameters"], sort_keys=True)
    return values


def _info_markdown(record: dict[str, Any]) -> str:
    def mm(value: float | None) -> str:
        return "-" if value is None else f"{value * 1e3:.4f}"

    verdict = "stable" if record["stable"] else f"UNSTABLE at {record['diverged_at_s']} s"
    return "\n".join([
        f"# {record['controller'].upper()}, disturbance: {record['disturbance']}",
        "",
        "| mean (mm) | rms (mm) | max (mm) | paper's mean (mm) | verdict |",
        "| ---: | ---: | ---: | ---: | --- |",
        f"| {mm(record['mean_error_m'])} | {mm(record['rms_error_m'])} | {mm(record['max_error_m'])} "
        f"| {mm(record['paper_mean_error_m'])} | {verdict} |",
        "",
        "## Parameters",
        "",
        "```json",
        json.dumps(record["parameters"], indent=2, sort_keys=True),
        "```",
    ])


# --- the layout ------------------------------------------------------------------------------------

def blueprint(scenarios: Sequence[Scenario]) -> Any:
    """The default layout: tabs of grids, one column per disturbance, AFC and PD overlaid in each view.

    Tab 1 mirrors the paper's Figs. 6-13: the path in the plane (top row) and the track error
    (bottom row) per disturbance. Tab 2: AFC's −Td* over the true Td, and IN over diag(H). Then a
    tab per disturbance with joint angles, joint errors, motor currents and joint torques (AFC and
    PD in each view), and one with every case's parameters and metrics.
    """
    import rerun.blueprint as rrb

    columns = _disturbance_columns(scenarios)
    by_column: dict[str, list[Scenario]] = defaultdict(list)
    for s in scenarios:
        by_column[case_path(s).rsplit("/", 1)[1]].append(s)
    bounds = rrb.VisualBounds2D(x_range=[-0.02, 0.4], y_range=[-0.26, 0.03])  # y flipped by /plane
    paths, errors = [], []
    for d in columns:
        roots = [case_path(s) for s in by_column[d]]
        paths.append(rrb.Spatial2DView(name=f"path: {d}", origin="/", visual_bounds=bounds,
                                       contents=[f"{REFERENCE}/plane/**", *(f"{r}/plane/**" for r in roots)]))
        errors.append(rrb.TimeSeriesView(name=f"track error [mm]: {d}", origin="/",
                                         contents=[f"{r}/track_error_mm" for r in roots]))
    tabs: list[Any] = [rrb.Grid(*paths, *errors, grid_columns=len(columns), name="Paper: path and track error")]
    afc = [(d, [case_path(s) for s in by_column[d] if s.controller_name == "afc"]) for d in columns]
    afc = [(d, roots) for d, roots in afc if roots]
    if afc:
        estimates = [rrb.TimeSeriesView(name=f"−Td* vs Td [N m]: {d}", origin="/",
                                        contents=[f"{r}/disturbance/**" for r in roots]) for d, roots in afc]
        inertias = [rrb.TimeSeriesView(name=f"IN vs diag(H) [kg m²]: {d}", origin="/",
                                       contents=[f"{r}/inertia/**" for r in roots]) for d, roots in afc]
        tabs.append(rrb.Grid(*estimates, *inertias, grid_columns=len(afc), name="AFC: estimate vs truth"))
    signals = (("joints/angle_rad", "joint angles [rad]"), ("joints/error_rad", "joint errors [rad]"),
               ("joints/current_a", "motor currents [A]"), ("joints/torque_nm", "joint torques [N m]"))
    for d in columns:
        roots = [case_path(s) for s in by_column[d]]
        views = [rrb.TimeSeriesView(name=f"{label}: {d}", origin="/",
                                    contents=[f"{r}/{entity}" for r in roots]
                                    + ([f"{REFERENCE}/joints/angle_rad"] if entity == "joints/angle_rad" else []))
                 for entity, label in signals]
        tabs.append(rrb.Grid(*views, grid_columns=2, name=f"Joints: {d}"))
    docs = [rrb.TextDocumentView(name=case_path(s), origin=f"{case_path(s)}/info") for s in scenarios]
    tabs.append(rrb.Grid(*docs, grid_columns=max(1, len(columns)), name="Parameters and metrics"))
    return rrb.Blueprint(
        rrb.Tabs(*tabs, active_tab=0),
        rrb.TimePanel(timeline=TIMELINE, state="expanded"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        auto_views=False,
    )


def _disturbance_columns(scenarios: Sequence[Scenario]) -> list[str]:
    """Disturbance segments in the paper's order first, then any others in order of appearance."""
    seen = list(dict.fromkeys(case_path(s).rsplit("/", 1)[1] for s in scenarios))
    return [d for d in DISTURBANCE_CASES if d in seen] + [d for d in seen if d not in DISTURBANCE_CASES]


# --- reading ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Series:
    """A scalar entity read back: time (k,) [s] and values (k, m)."""

    time_s: np.ndarray
    values: np.ndarray


@dataclass(frozen=True)
class RecordingContents:
    """What `read_recording` gives: scalar series, static info per case, entity paths, the time range."""

    series: dict[str, Series]
    paths_m: dict[str, np.ndarray]  # static line strip entity -> its first strip (k, 2) [m]
    info: dict[str, dict[str, Any]]  # case path -> AnyValues of its `info`
    entity_paths: set[str]
    time_range_s: tuple[float, float]
    has_blueprint: bool


def read_recording(path: Path) -> RecordingContents:
    """Read a recording written by `write_recording` (rerun.chunk.RrdReader)."""
    from rerun.chunk import RrdReader

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            reader = RrdReader(path)
            store = reader.stream().collect()
        except Exception as error:  # the bindings raise RuntimeError, ValueError, OSError
            raise OutputError(f"cannot read recording '{path}': {str(error).splitlines()[0]}") from None
    if any("no footer" in str(w.message) for w in caught):  # every file written here ends with one
        raise OutputError(f"recording '{path}' is incomplete (no footer): its run was interrupted?")
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = defaultdict(list)
    info: dict[str, dict[str, Any]] = {}
    strips: dict[str, np.ndarray] = {}
    paths: set[str] = set()
    start, end = math.inf, -math.inf
    for chunk in store.stream():
        entity = chunk.entity_path.replace("\\", "")
        paths.add(entity)
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if TIMELINE in names:
            ns = batch.column(TIMELINE).cast("int64").to_numpy()
            start, end = min(start, ns.min() * 1e-9), max(end, ns.max() * 1e-9)
            if "Scalars:scalars" in names:
                column = batch.column("Scalars:scalars")
                values = column.flatten().to_numpy().reshape(len(ns), -1)
                parts[entity].append((ns * 1e-9, values))
        if chunk.is_static and "LineStrips2D:strips" in names:
            strip = batch.column("LineStrips2D:strips")[0][0]  # first row, first strip
            strips[entity] = np.asarray(strip.values.flatten(), dtype=float).reshape(-1, 2)
        if entity.endswith("/info") and chunk.is_static:
            for name in names:
                if name.startswith(("rerun.", "TextDocument:")):
                    continue
                cell = batch.column(name).to_pylist()[0]
                info.setdefault(entity.rsplit("/", 1)[0], {})[name] = cell[0] if len(cell) == 1 else cell
    series = {}
    for entity, pieces in parts.items():
        t = np.concatenate([p[0] for p in pieces])
        v = np.concatenate([p[1] for p in pieces])
        order = np.argsort(t, kind="stable")
        series[entity] = Series(time_s=t[order], values=v[order])
    return RecordingContents(series=series, paths_m=strips, info=info, entity_paths=paths,
                             time_range_s=(start, end), has_blueprint=bool(reader.blueprints()))


# --- opening ---------------------------------------------------------------------------------------

class ViewerError(RuntimeError):
    """The viewer cannot or must not be opened (no display, CI, no rerun command, not a recording)."""


def recording_file(path: Path) -> Path:
    """The .rrd a `view` argument names: the file itself, or RECORDING_FILE inside a folder."""
    file = path / RECORDING_FILE if path.is_dir() else path
    if not file.is_file():
        raise ViewerError(f"no recording at '{file}'")
    with open(file, "rb") as handle:
        if handle.read(3) != b"RRF":
            raise ViewerError(f"'{file}' is not a rerun recording (.rrd)")
    return file


def headless_reason(environ: dict[str, str] | None = None, platform: str | None = None) -> str | None:
    """Why no viewer may be opened here (CI, or Linux without a display), or None when one may."""
    env = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if env.get("CI", "").strip().lower() not in ("", "0", "false", "no"):
        return "CI is set"
    if platform.startswith("linux") and not (env.get("DISPLAY") or env.get("WAYLAND_DISPLAY")):
        return "no display (neither DISPLAY nor WAYLAND_DISPLAY is set)"
    return None


def viewer_command(path: Path) -> list[str]:
    """The command that opens a recording in rerun's viewer; ViewerError where none may be opened."""
    file = recording_file(path)
    reason = headless_reason()
    if reason is not None:
        raise ViewerError(f"not opening a viewer: {reason}; on a machine with a display run `rerun {file}`")
    beside = shutil.which("rerun", path=str(Path(sys.executable).parent))
    executable = beside or shutil.which("rerun")
    if executable is None:
        raise ViewerError("the `rerun` command is not installed (it comes with the rerun-sdk package)")
    return [executable, str(file)]
