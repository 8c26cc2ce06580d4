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
| `disturbance/true_nm`         | Scalars (2)         | t_0 … t_{n-1}            | Td of the applied disturbances [N m] (each kind's `joint_torque`; absent when one kind cannot tell it from the state, e.g. a payload change) |
| `disturbance/estimate_nm`     | Scalars (2)         | t_0 … t_{n-1}            | controllers that estimate it (AFC, TDC, DOB): −Td*, the estimate of Td [N m] (see below) |
| `inertia/estimate_kgm2`       | Scalars (2)         | t_0 … t_{n-1}            | the same controllers: IN = c·diag(H) at the measured angles [kg m^2] |
| `inertia/diag_h_kgm2`         | Scalars (2)         | t_0 … t_{n-1}            | the same controllers: diag(H) of the simulated arm [kg m^2] |

AFC's Td* = Tq − IN·θ̈ is the torque it adds to cancel the disturbance: with this project's
sign (a disturbance adds to the motor torque, H θ̈ + C = Tq + Td) it estimates −Td, so the
recording logs −Td* to lay the estimate over the truth. Td* of step k is computed at t_k from
the torque and acceleration measured over step k−1, so it lags Td by one step. Which
controllers log it is what they declare (`Controller.signals_exposed`); colours and legends are
the controllers' own (`Controller.color`, `Controller.label`).

The timeline is `sim_time` (simulated time, a duration). A scenario that diverged is logged up
to its last state before the divergence (`diverged_at_s` in its `info`), not frozen afterwards.
The recording's property `run` holds the command and the versions. The default blueprint is
stored in the file and made active.

Two writers give the same file. `write_recording` logs a run's kept traces after it, in this
process. `StreamedRecording` (what `bench` and `run` use) starts a second process that imports
rerun while this one simulates; `simulate(..., on_block=...)` hands it the traces block by block
(`simulation.TraceBlock`), and it logs each block, or a backlog of them, as whole columns
(`send_columns`, one call per entity), so that the series of an entity come in a few chunks
that readers join. When the run ends, only the last block, each case's `info` and static path,
and the flush are left to wait for.
Files are written under a temporary name in the same folder and renamed into place, so a
failure or an interruption never leaves a file under the final name.
"""

from __future__ import annotations

import atexit
import json
import math
import os
import pickle
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import warnings
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from afc_mujoco.arms.kinematics import TwoLinkKinematics
from afc_mujoco.arms.model import ArmVariant, build_batch, load_arm_model
from afc_mujoco.controllers import CONTROLLERS
from afc_mujoco.controllers.dynamics import DynamicsModel
from afc_mujoco.disturbances.base import joint_torque
from afc_mujoco.errors import AfcMujocoError
from afc_mujoco.paper.table import DISTURBANCE_CASES
from afc_mujoco.results import OutputError, case_record, create_temporary, versions
from afc_mujoco.sim.scenario import Scenario
from afc_mujoco.sim.simulation import ScenarioResult, TraceBlock

RECORDING_FILE = "recording.rrd"
APPLICATION_ID = "afc_mujoco"
TIMELINE = "sim_time"
ARM_RATE_HZ = 50.0
TRUTH_COLORS = ((90, 90, 90), (175, 175, 175))  # shoulder, elbow of what only the simulation knows
DESIRED_COLOR = (110, 110, 110)
# Every scalar entity of a case: path under the case -> (legend names, the controller signal it needs).
# "{C}" is the controller's label, so that legends stay clear where views overlay controllers.
SCALAR_ENTITIES: dict[str, tuple[tuple[str, ...], str | None]] = {
    "track_error_mm": (("{C} track error",), None),
    "joints/angle_rad": (("{C} shoulder", "{C} elbow"), None),
    "joints/error_rad": (("{C} shoulder", "{C} elbow"), None),
    "joints/current_a": (("{C} shoulder", "{C} elbow"), None),
    "joints/torque_nm": (("{C} shoulder", "{C} elbow"), None),
    "disturbance/true_nm": (("Td shoulder (true)", "Td elbow (true)"), None),
    "disturbance/estimate_nm": (("−Td* shoulder ({C})", "−Td* elbow ({C})"), "disturbance_estimate_nm"),
    "inertia/estimate_kgm2": (("IN shoulder ({C})", "IN elbow ({C})"), "inertia_estimate_kgm2"),
    "inertia/diag_h_kgm2": (("H11 (true)", "H22 (true)"), "inertia_estimate_kgm2"),
}
TRUTHS = {"disturbance/true_nm", "inertia/diag_h_kgm2", "reference"}  # drawn wide, in grey
STATIC_ENTITIES = ("info", "plane", "plane/actual")
REFERENCE = "/reference"
REFERENCE_PATHS = (f"{REFERENCE}/plane", f"{REFERENCE}/plane/desired", f"{REFERENCE}/joints/angle_rad")


def case_path(scenario: Scenario) -> str:
    """Entity path of a scenario: `/{controller}/{disturbance}`, '+' in the name written as '_'."""
    return f"/{scenario.controller_name}/{scenario.disturbance_name.replace('+', '_')}"


def controller_color(name: str) -> tuple[int, int, int]:
    """The RGB colour (0-255) of a controller's paths and shoulder series."""
    return CONTROLLERS.get(name).color


def elbow_color(name: str) -> tuple[int, int, int]:
    """A lighter tint of the controller's colour, for its elbow series."""
    return tuple(int(round(c + 0.45 * (255 - c))) for c in controller_color(name))  # type: ignore[return-value]


def controller_label(name: str) -> str:
    """The controller's name in legends, e.g. 'AFC'."""
    return CONTROLLERS.get(name).label


def documented_paths(scenario: Scenario) -> list[str]:
    """Every entity path a recording holds for this scenario (the table in the module docstring)."""
    root = case_path(scenario)
    signals = scenario.controller_class.signals_exposed
    paths = [f"{root}/{p}" for p in (*STATIC_ENTITIES, "plane/arm")]
    paths += [f"{root}/{p}" for p, (_, needs) in SCALAR_ENTITIES.items()
              if (needs is None or needs in signals)
              and not (p == "disturbance/true_nm" and not has_true_disturbance(scenario))]
    return paths


def has_true_disturbance(scenario: Scenario) -> bool:
    """Whether every disturbance of the scenario can tell its joint torque from the state."""
    q = np.zeros((1, 2))
    return joint_torque(scenario.disturbances, _kinematics(), q, q, np.zeros(1)) is not None


@lru_cache(maxsize=1)
def _kinematics() -> TwoLinkKinematics:
    return TwoLinkKinematics.from_model(load_arm_model())


# --- derived series: only a simulation knows them -------------------------------------------------

def true_disturbance(scenario: Scenario, q: np.ndarray, qd: np.ndarray, time_s: np.ndarray,
                     kinematics: TwoLinkKinematics) -> np.ndarray | None:
    """Td (k, 2) [N m] at the joints of the scenario's disturbances acting together, at instants
    time_s (k,) [s], angles q and velocities qd (k, 2); None where a kind cannot tell it.

    The recording evaluates it at t_0 … t_{n-1} and the states at those instants, as the
    simulation holds the inputs over each step.
    """
    return joint_torque(scenario.disturbances, kinematics, q, qd, time_s)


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
        dynamics = DynamicsModel(batch, slice(None))

        def diagonal(q1: float, q2: float) -> np.ndarray:
            return dynamics.inertia_diagonal(np.array([[q1, q2]]))[0].copy()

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

    All in this process, after the run; `StreamedRecording` writes the same file while the run
    goes on. command: the command that produced the run, stored as a property. Raise OutputError,
    with no file left under path nor beside it, when the file cannot be written.
    """
    import rerun as rr  # a heavy import (about 0.4 s): only when recording

    if not results or any(r.traces is None for r in results):
        raise ValueError("recording needs traces: simulate(..., keep_traces=True)")
    scenarios = [r.scenario for r in results]
    _check_one_file(scenarios)
    temporary = create_temporary(path, "recording")
    rec = rr.RecordingStream(APPLICATION_ID)
    try:
        try:
            rec.save(temporary)
        except RuntimeError as error:
            raise OutputError(f"cannot write recording '{path}': {error}") from None
        log = _Log(rec, scenarios)
        log.start(command, versions())
        log.layout()
        log.rows(_Rows.of_results(results))
        log.end([case_record(r) for r in results])
        rec.disconnect()  # flushes and closes the file
        _commit(temporary, path)
    except BaseException:
        rec.disconnect()
        temporary.unlink(missing_ok=True)
        raise
    return path


def _check_one_file(scenarios: Sequence[Scenario]) -> None:
    if len({(s.path, s.simulation) for s in scenarios}) != 1:
        raise ValueError("one recording holds scenarios of one path and one simulation setting")


def _commit(temporary: Path, path: Path) -> None:
    """Rename the written temporary file to path; OutputError if it is empty or cannot be renamed."""
    if temporary.stat().st_size == 0:
        raise OutputError(f"cannot write recording '{path}': nothing was written")
    try:
        os.replace(temporary, path)
    except OSError as error:
        raise OutputError(f"cannot write recording '{path}': {error.strerror or error}") from None


@dataclass(frozen=True)
class _CaseRows:
    """One case's rows of a `_Rows`: states (S,) and inputs (I,), none after a divergence."""

    q: np.ndarray  # (S, 2) [rad]
    qd: np.ndarray  # (S, 2) [rad/s]
    error_m: np.ndarray  # (S,) [m]
    current_a: np.ndarray  # (I, 2) [A]
    torque_measured_nm: np.ndarray  # (I, 2) [N m]
    disturbance_estimate_nm: np.ndarray | None  # (I, 2) the controller's Td*; None if it exposes none
    inertia_estimate: np.ndarray | None  # (I, 2) [kg m^2]; None if it exposes none

    @staticmethod
    def cut(scenario: Scenario, diverged_at_s: float | None, start: int, q: np.ndarray, qd: np.ndarray,
            error_m: np.ndarray, current_a: np.ndarray, torque_nm: np.ndarray, estimate_nm: np.ndarray | None,
            inertia: np.ndarray | None) -> _CaseRows:
        """The rows from step `start` on that the case simulated: up to its last state before a divergence.

        A diverged arm is frozen at rest with zero error; logging that would look like tracking.
        Diverged at step d, the states before d and the inputs before d−1 are kept (at least t_0).
        """
        keep = math.inf if diverged_at_s is None else max(1, round(diverged_at_s / scenario.simulation.timestep_s))
        states, inputs = int(min(len(q), max(0, keep - start))), int(min(len(current_a), max(0, keep - 1 - start)))
        signals = scenario.controller_class.signals_exposed
        estimate = estimate_nm[:inputs] if estimate_nm is not None and "disturbance_estimate_nm" in signals else None
        inertia_rows = inertia[:inputs] if inertia is not None and "inertia_estimate_kgm2" in signals else None
        return _CaseRows(q=q[:states], qd=qd[:states], error_m=error_m[:states], current_a=current_a[:inputs],
                         torque_measured_nm=torque_nm[:inputs], disturbance_estimate_nm=estimate,
                         inertia_estimate=inertia_rows)


@dataclass(frozen=True)
class _Rows:
    """Rows start, start+1, … of every case of a file (in the file's order): what one logging pass sends.

    Reference and timeline: S rows (states t_start …); each case: up to S states and I inputs.
    """

    start: int
    time_s: np.ndarray  # (S,) [s]
    q_desired: np.ndarray  # (S, 2) [rad]
    end_point_desired: np.ndarray  # (S, 2) [m]
    cases: list[_CaseRows]

    @staticmethod
    def of_results(results: Sequence[ScenarioResult]) -> _Rows:
        """Every row of the results' traces."""
        traces = [r.traces for r in results]
        first = traces[0]
        assert first is not None
        cases = [_CaseRows.cut(r.scenario, r.diverged_at_s, 0, t.q, t.qd, t.error_m, t.current_a, t.torque_measured_nm,
                               t.disturbance_estimate_nm, t.inertia_estimate)
                 for r, t in zip(results, traces, strict=True) if t is not None]
        return _Rows(start=0, time_s=first.time_s, q_desired=first.q_desired,
                     end_point_desired=first.end_point_desired, cases=cases)

    @staticmethod
    def of_blocks(blocks: list[dict[str, Any]], scenarios: Sequence[Scenario]) -> _Rows:
        """The rows of consecutive TraceBlocks (as `StreamedRecording.add` sends them), joined."""
        last = blocks[-1]
        if len(blocks) == 1:
            block = last
        else:
            block = {name: np.concatenate([b[name] for b in blocks]) for name in _BLOCK_ARRAYS}
        cases: list[_CaseRows | None] = [None] * len(scenarios)
        start = blocks[0]["start"]
        for arm, index in enumerate(last["scenarios"]):  # the divergences as far as the run got
            cases[index] = _CaseRows.cut(
                scenarios[index], last["diverged_at_s"][arm], start, block["q"][:, arm], block["qd"][:, arm],
                block["error_m"][:, arm],
                block["current_a"][:, arm], block["torque_measured_nm"][:, arm],
                block["disturbance_estimate_nm"][:, arm], block["inertia_estimate"][:, arm])
        if any(c is None for c in cases):
            raise ValueError("the blocks do not hold every scenario of the recording")
        return _Rows(start=start, time_s=block["time_s"], q_desired=block["q_desired"],
                     end_point_desired=block["end_point_desired"], cases=cases)  # type: ignore[arg-type]


# The TraceBlock fields a recording uses, in what StreamedRecording sends.
_BLOCK_ARRAYS = ("time_s", "q", "qd", "q_desired", "end_point_desired", "error_m", "current_a", "torque_measured_nm",
                 "disturbance_estimate_nm", "inertia_estimate")


class _Log:
    """What one file receives: the start (properties, the plane's static parts), the layout, rows of
    every case as whole columns (once, or block after block), and the end (each case's info and the
    static paths, which need every row).
    """

    def __init__(self, rec: Any, scenarios: Sequence[Scenario]) -> None:
        self.rec = rec
        self.scenarios = list(scenarios)
        self.kinematics = TwoLinkKinematics.from_model(load_arm_model())
        timestep_s = self.scenarios[0].simulation.timestep_s
        self.arm_stride = max(1, round(1.0 / (ARM_RATE_HZ * timestep_s)))
        self.styles: dict[tuple[str, str], Any] = {}
        self.styled: set[str] = set()  # entities whose style is logged (with their first rows)
        self.end_points: list[list[np.ndarray]] = [[] for _ in self.scenarios]  # for plane/actual
        self.desired: list[np.ndarray] = []

    def start(self, command: str, versions: dict[str, str]) -> None:
        """The run's properties and the static parts of the plane."""
        import rerun as rr

        rec = self.rec
        rec.send_recording_name(f"afc-mujoco {command}")
        rec.send_property("run", rr.AnyValues(command=command, **versions))  # type: ignore[arg-type]
        flip = rr.Transform3D(scale=[1.0, -1.0, 1.0])
        rec.log(f"{REFERENCE}/plane", flip, static=True, strict=True)
        for scenario in self.scenarios:
            root, color = case_path(scenario), controller_color(scenario.controller_name)
            rec.log(f"{root}/plane", flip, static=True, strict=True)
            arm = rr.LineStrips2D.from_fields(colors=[color], radii=rr.Radius.ui_points(2.0))
            rec.log(f"{root}/plane/arm", arm, static=True, strict=True)
            if "inertia_estimate_kgm2" in scenario.controller_class.signals_exposed:
                _InertiaDiagonalOfElbow.of(scenario.payload_mass_kg)  # fitted now, not with the last rows

    def layout(self) -> None:
        """The default blueprint (any time before the end: it is stored apart from the data)."""
        self.rec.send_blueprint(blueprint(self.scenarios), make_active=True, make_default=True)

    def rows(self, rows: _Rows) -> None:
        """Rows of every case (and of the reference) as whole columns."""
        columns = _Columns(rows.time_s)
        self.desired.append(rows.end_point_desired)
        reference = columns.time(len(rows.time_s))
        self.series(f"{REFERENCE}/joints/angle_rad", "reference", "", reference, rows.q_desired)
        for i, (scenario, case) in enumerate(zip(self.scenarios, rows.cases, strict=True)):
            self.end_points[i].append(_log_case(self, scenario, case, rows, columns))

    def end(self, records: Sequence[dict[str, Any]]) -> None:
        """Each case's parameters and metrics (records as results.json has them) and the static paths."""
        import rerun as rr

        rec = self.rec
        desired = np.concatenate(self.desired)
        rec.log(f"{REFERENCE}/plane/desired", rr.LineStrips2D([desired], colors=[DESIRED_COLOR],
                                                              radii=rr.Radius.ui_points(2.5), labels=["desired"]),
                static=True, strict=True)
        for scenario, record, end_points in zip(self.scenarios, records, self.end_points, strict=True):
            root, controller = case_path(scenario), scenario.controller_name
            rec.log(f"{root}/info", rr.TextDocument(_info_markdown(record), media_type="text/markdown"),
                    rr.AnyValues(**_info_values(record)), static=True, strict=True)
            actual = rr.LineStrips2D([np.concatenate(end_points)], colors=[controller_color(controller)],
                                     radii=rr.Radius.ui_points(0.75), labels=[controller_label(controller)])
            rec.log(f"{root}/plane/actual", actual, static=True, strict=True)

    def series(self, entity: str, name: str, controller: str, index: Any, values: np.ndarray) -> None:
        """Scalar rows of one entity; its style (static) with its first rows."""
        import rerun as rr

        if len(values) == 0:  # e.g. diverged at the first step: nothing but the start state
            return
        if entity not in self.styled:
            self.rec.log(entity, self.style(name, controller), static=True, strict=True)
            self.styled.add(entity)
        self.rec.send_columns(entity, indexes=[index], columns=rr.Scalars.columns(scalars=values), strict=True)

    def style(self, name: str, controller: str) -> Any:
        """The legend, colours and widths of a scalar entity (built once per file)."""
        import rerun as rr

        if (name, controller) not in self.styles:
            names, _ = SCALAR_ENTITIES.get(name, (("shoulder desired", "elbow desired"), None))
            if name == "track_error_mm":
                colors, widths = [controller_color(controller)], [1.5]
            elif name in TRUTHS:
                colors, widths = list(TRUTH_COLORS), [3.5, 3.5]
            else:
                colors, widths = [controller_color(controller), elbow_color(controller)], [1.2, 1.2]
            label = controller_label(controller) if controller else ""
            legend = [n.replace("{C}", label) for n in names]
            self.styles[name, controller] = rr.SeriesLines(names=legend, colors=colors, widths=widths)
        return self.styles[name, controller]


class _Columns:
    """Time columns of one pass of rows, shared by its cases (built once, reused).

    time_s: the pass's timeline t_start … [s]; every case's samples are a prefix of it.
    """

    def __init__(self, time_s: np.ndarray) -> None:
        self.time_s = time_s
        self.times: dict[tuple[int, int, int], Any] = {}

    def time(self, samples: int, stride: int = 1, offset: int = 0) -> Any:
        """The time column of the first `samples` instants, every `stride`-th from `offset`."""
        import rerun as rr

        if (samples, stride, offset) not in self.times:
            self.times[samples, stride, offset] = rr.TimeColumn(
                TIMELINE, duration=self.time_s[offset:samples:stride])
        return self.times[samples, stride, offset]


def _log_case(log: _Log, scenario: Scenario, case: _CaseRows, rows: _Rows, columns: _Columns) -> np.ndarray:
    """One case's rows: the arm at ARM_RATE_HZ and every scalar series. Returns the rows' end points (S, 2)."""
    import rerun as rr

    root, controller, kinematics = case_path(scenario), scenario.controller_name, log.kinematics
    states, inputs = len(case.q), len(case.current_a)
    end_point = kinematics.end_point(case.q)
    offset = -rows.start % log.arm_stride  # the arm's frames are the states at multiples of the stride
    q, tip = case.q[offset::log.arm_stride], end_point[offset::log.arm_stride]
    if len(q):
        arm = np.stack([np.broadcast_to(np.asarray(kinematics.base), q.shape), kinematics.elbow(q), tip],
                       axis=1)  # (frames, 3, 2)
        log.rec.send_columns(f"{root}/plane/arm", indexes=[columns.time(states, log.arm_stride, offset)],
                             columns=rr.LineStrips2D.columns(strips=arm), strict=True)

    state, steps = columns.time(states), columns.time(inputs)
    q_inputs = case.q[:inputs]  # the angles at t_k, while step k's inputs apply
    series: dict[str, tuple[Any, np.ndarray]] = {
        "track_error_mm": (state, case.error_m * 1e3),
        "joints/angle_rad": (state, case.q),
        "joints/error_rad": (state, rows.q_desired[:states] - case.q),
        "joints/current_a": (steps, case.current_a),
        "joints/torque_nm": (steps, case.torque_measured_nm),
    }
    truth = true_disturbance(scenario, q_inputs, case.qd[:inputs], rows.time_s[:inputs], kinematics)
    if truth is not None:
        series["disturbance/true_nm"] = (steps, truth)
    if case.disturbance_estimate_nm is not None and case.inertia_estimate is not None:
        series["disturbance/estimate_nm"] = (steps, -case.disturbance_estimate_nm)
        series["inertia/estimate_kgm2"] = (steps, case.inertia_estimate)
        series["inertia/diag_h_kgm2"] = (steps, plant_inertia_diagonal(scenario, q_inputs))
    for name, (index, values) in series.items():
        log.series(f"{root}/{name}", name, controller, index, values)
    return end_point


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


# --- writing while the simulation runs -------------------------------------------------------------

class StreamedRecording:
    """A recording written by a second process while the simulation runs, block after block.

        with StreamedRecording(path, scenarios, command="bench") as recording:
            results = simulate(scenarios, on_block=recording.add)
            recording.finish(results)
            ...  # write what depends on the recording being complete

    The recording process starts here, so that it imports rerun while this one simulates. `add`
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
        _check_one_file(scenarios)
        self.path = path
        self.keep_process = keep_process
        self.temporary = create_temporary(path, "recording")
        self._outbox: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self._committed = self._closed = False
        self._sender: threading.Thread | None = None
        try:
            self._process = _RecordingProcess.take()
        except BaseException as error:
            self.temporary.unlink(missing_ok=True)
            if isinstance(error, OSError):
                raise OutputError(f"cannot write recording '{path}': cannot start a process: {error}") from None
            raise
        try:
            self._sender = threading.Thread(target=self._send, name="afc-mujoco recording", daemon=True)
            self._sender.start()
            self._put(("start", {"temporary": str(self.temporary), "scenarios": list(scenarios),
                                 "command": command, "versions": versions(), "keep": keep_process}))
        except BaseException:  # not yet in a `with` block: clean up here
            self.close()
            raise

    def add(self, block: TraceBlock) -> None:
        """`simulate`'s on_block: hand the block's rows to the recording process (copied now)."""
        self._put(("rows", {"start": block.start, "scenarios": block.scenarios,
                            "diverged_at_s": block.diverged_at_s,
                            **{name: getattr(block, name) for name in _BLOCK_ARRAYS}}))

    def finish(self, results: Sequence[ScenarioResult]) -> Path:
        """Send the results' records, wait for the file and rename it to path; OutputError if it fails."""
        assert self._sender is not None
        self._put(("end", [case_record(r) for r in results]))
        self._outbox.put(None)
        self._sender.join()
        kind, message = self._process.reply()
        if kind != "ok":
            raise OutputError(f"cannot write recording '{self.path}': {message}")
        _commit(self.temporary, self.path)
        self._committed = True
        return self.path

    def close(self) -> None:
        """Keep or reap the process of a finished recording; otherwise stop it and remove the temporary file."""
        if self._closed:
            return
        self._closed = True
        if self._committed and self.keep_process:
            self._process.park()
        else:
            self._process.stop(kill=not self._committed)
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
            while (data := self._outbox.get()) is not None:
                pipe.write(data)
                pipe.flush()
        except OSError:  # the process ended: finish() reports why
            pass


class _RecordingProcess:
    """A recording process (`_serve`), and the file its stderr goes to, for the error messages."""

    idle: list[_RecordingProcess] = []  # at most one, waiting for its next recording

    def __init__(self) -> None:
        self.stderr = tempfile.TemporaryFile()
        try:
            self.popen = subprocess.Popen(
                [sys.executable, "-c", _SERVE], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.stderr,
                env={**os.environ, "MUJOCO_GL": "disable"})  # it never renders: skip importing OpenGL
        except BaseException:
            self.stderr.close()
            raise

    @classmethod
    def take(cls) -> _RecordingProcess:
        """An idle process of an earlier recording if one is still there, or a new one."""
        while cls.idle:
            process = cls.idle.pop()
            if process.popen.poll() is None:
                return process
            process.stop(kill=True)
        return cls()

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
def _stop_idle_processes() -> None:
    while _RecordingProcess.idle:
        _RecordingProcess.idle.pop().stop(kill=False)


_SERVE = (f"import sys; sys.path.insert(0, {str(Path(__file__).resolve().parents[2])!r}); "
          "from afc_mujoco.recording.recording import _serve; _serve()")


def _serve() -> None:
    """The recording process of StreamedRecording: pickled messages on stdin, replies on stdout.

    For each recording: ("start", header), ("rows", block) …, ("end", records), answered by
    ("ok", None) once the file is complete, or ("error", one line). After an "ok" of a header
    with "keep", it waits for the next "start"; otherwise, and at the end of its input, it exits.
    When the input ends in the middle of a recording (the parent is gone), it removes the
    temporary file and replies nothing.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle: it stops this process
    _off_the_parents_core()  # before any thread starts, so that they all inherit it
    reply = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # stray output must not mix with the replies
    inbox: queue.SimpleQueue[tuple[str, Any] | None] = queue.SimpleQueue()
    threading.Thread(target=_receive, args=(sys.stdin.buffer, inbox), daemon=True).start()
    while (message := inbox.get()) is not None:
        kind, header = message
        if kind != "start":
            continue
        try:
            outcome = _write_stream(header, inbox)
        except Exception as error:  # the bindings raise RuntimeError, ValueError, OSError
            outcome = ("error", (str(error).splitlines() or [type(error).__name__])[0])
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
    """Unpickle messages from source into inbox as they arrive; None at the end."""
    try:
        while True:
            inbox.put(pickle.load(source))
    except Exception:  # EOFError at the end; a truncated message if the parent died mid-way
        inbox.put(None)


def _write_stream(header: dict[str, Any], inbox: queue.SimpleQueue) -> tuple[str, Any] | None:
    """One recording from its "start" header to its "end": the outcome, or None if the input ended."""
    import rerun as rr

    _off_the_parents_core()  # again: a kept process's parent may have moved; rerun's new threads follow
    rec = rr.RecordingStream(APPLICATION_ID)
    try:
        rec.save(header["temporary"])
    except RuntimeError as error:
        return "error", str(error)
    scenarios = header["scenarios"]
    log = _Log(rec, scenarios)
    log.start(header["command"], header["versions"])
    rows = scenarios[0].simulation.n_steps + 1  # state rows of the whole run
    pending: list[dict[str, Any]] = []
    laid_out = False  # the layout waits for a moment with no rows to log: rows first
    with open(header["temporary"], "rb") as written:
        while (message := inbox.get()) is not None:
            kind, payload = message
            if kind == "rows":
                pending.append(payload)
                if not inbox.empty():
                    continue  # a backlog (say, while rerun was imported): one pass for all of it
                # Each pass costs a call per entity: join blocks until they are as many rows as are
                # still to come (a few passes in all), so that the last pass before the end is done
                # long before it, and the end is left with only the last block.
                received = payload["start"] + len(payload["time_s"])
                if received - pending[0]["start"] < rows - received:
                    continue
                log.rows(_Rows.of_blocks(pending, scenarios))
                pending = []
                if not laid_out and inbox.empty():
                    log.layout()
                    laid_out = True
                rec.flush()
                _write_back(written.fileno())
            elif kind == "end":
                if pending:
                    log.rows(_Rows.of_blocks(pending, scenarios))
                if not laid_out:
                    log.layout()
                log.end(payload)
                rec.disconnect()  # flushes and closes the file
                return "ok", None
    return None


def _write_back(fd: int) -> None:
    """Have the kernel write out what the file holds so far, while the simulation runs.

    Renaming a file over an existing one makes ext4 start writing out all of the new file first
    (about 10 ms for 18 MB, at the very end); written out pass by pass, little is left by then.
    """
    try:
        (os.fdatasync if hasattr(os, "fdatasync") else os.fsync)(fd)
    except OSError:
        pass  # only an optimisation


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
    estimating = [(d, [case_path(s) for s in by_column[d]
                       if "disturbance_estimate_nm" in s.controller_class.signals_exposed]) for d in columns]
    afc = [(d, roots) for d, roots in estimating if roots]
    if afc:
        estimates = [rrb.TimeSeriesView(name=f"−Td* vs Td [N m]: {d}", origin="/",
                                        contents=[f"{r}/disturbance/**" for r in roots]) for d, roots in afc]
        inertias = [rrb.TimeSeriesView(name=f"IN vs diag(H) [kg m²]: {d}", origin="/",
                                       contents=[f"{r}/inertia/**" for r in roots]) for d, roots in afc]
        tabs.append(rrb.Grid(*estimates, *inertias, grid_columns=len(afc), name="Estimates vs truth"))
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

class ViewerError(AfcMujocoError, RuntimeError):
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
