"""The simulation loop: steps a batch of independent scenarios together in one MuJoCo model.

Per step k (time t_k = k·h): read the sensors, let each controller compute motor currents from
the measurement and the reference at t_k, apply the disturbances, `mj_step`, then measure the
track error at t_{k+1}. A single run is a batch of one. Scenarios that share simulation settings
and path run in one batch; an arm that diverges (see `metrics`) is stopped and frozen at rest, and
the others go on exactly as if it were not there.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from dataclasses import dataclass
from itertools import groupby

import mujoco
import numpy as np

from afc_mujoco.arms.kinematics import TwoLinkKinematics
from afc_mujoco.arms.model import ArmVariant, BatchModel, build_batch
from afc_mujoco.arms.path import JointReference, joint_reference
from afc_mujoco.controllers import Controller, ControllerContext, Measurement, ReferenceSample
from afc_mujoco.controllers.dynamics import DynamicsModel
from afc_mujoco.disturbances import DisturbanceSet
from afc_mujoco.sim.metrics import (
    MAX_CURRENT_A,
    MAX_JOINT_SPEED_RAD_S,
    MAX_TRACK_ERROR_M,
    ErrorAccumulator,
    TrackingMetrics,
    diverged_current,
    diverged_state,
)
from afc_mujoco.sim.scenario import INTEGRATORS, Scenario

ProgressCallback = Callable[[int], None]
BLOCK_STEPS = 1000  # steps per TraceBlock handed to on_block while a batch runs
_max, _min = np.maximum.reduce, np.minimum.reduce  # whole-array max/min; NaN propagates


@dataclass(frozen=True)
class Traces:
    """Time series of one scenario. State-like series have n_steps+1 samples at t_0 … t_n;
    per-step inputs have n_steps samples at t_0 … t_{n-1} (held over the step)."""

    time_s: np.ndarray  # (T+1,)
    q: np.ndarray  # (T+1, 2) [rad]
    qd: np.ndarray  # (T+1, 2) [rad/s]
    q_desired: np.ndarray  # (T+1, 2) [rad]
    end_point: np.ndarray  # (T+1, 2) [m]
    end_point_desired: np.ndarray  # (T+1, 2) [m]
    error_m: np.ndarray  # (T+1,) [m]; sample 0 is the start, metrics use 1 … T
    current_a: np.ndarray  # (T, 2) [A]
    torque_measured_nm: np.ndarray  # (T, 2) [N m] the torque sensor read during each step
    disturbance_estimate_nm: np.ndarray | None  # (T, 2) the controller's Td*; None if it exposes none
    inertia_estimate: np.ndarray | None  # (T, 2) the controller's IN [kg m^2]; None if it exposes none


@dataclass(frozen=True)
class TraceBlock:
    """Rows of a batch's traces that are final, handed to `simulate`'s on_block while the batch runs.

    The series are those of Traces, for the rows start, start+1, … of every arm of the batch:
    state-like series (S,) and per-step inputs (I,), with the arms along axis 1 (arm a is the
    scenario `scenarios[a]`, an index into the list given to `simulate`). S = I except in a
    batch's last block, which also holds the final state (S = I + 1). A row is handed over once
    no later divergence can cut it: a scenario that diverged at step d (`diverged_at_s` = d·h,
    None while stable) is frozen from state d on, and only its states before d and inputs before
    d−1 are what it simulated. The arrays are views, valid only during the call: copy what you keep.
    """

    start: int  # step index of the first row
    scenarios: tuple[int, ...]  # (n,) the scenario of each arm
    diverged_at_s: tuple[float | None, ...]  # (n,) as in ScenarioResult, as far as the run got
    time_s: np.ndarray  # (S,)
    q: np.ndarray  # (S, n, 2) [rad]
    qd: np.ndarray  # (S, n, 2) [rad/s]
    q_desired: np.ndarray  # (S, 2) [rad]
    end_point_desired: np.ndarray  # (S, 2) [m]
    error_m: np.ndarray  # (S, n) [m]
    current_a: np.ndarray  # (I, n, 2) [A]
    torque_measured_nm: np.ndarray  # (I, n, 2) [N m]
    disturbance_estimate_nm: np.ndarray  # (I, n, 2) the controllers' Td*; NaN where one exposes none
    inertia_estimate: np.ndarray  # (I, n, 2) the controllers' IN [kg m^2]; NaN where one exposes none


BlockCallback = Callable[[TraceBlock], None]


@dataclass(frozen=True)
class ScenarioResult:
    """Outcome of one scenario: metrics are None when it diverged."""

    scenario: Scenario
    stable: bool
    diverged_at_s: float | None
    metrics: TrackingMetrics | None
    traces: Traces | None
    peak_current_a: float | None = None  # largest |motor current| over the run [A]; None when it diverged


def simulate(
    scenarios: list[Scenario], *, keep_traces: bool = False, progress: ProgressCallback | None = None,
    on_block: BlockCallback | None = None, block_steps: int = BLOCK_STEPS,
) -> list[ScenarioResult]:
    """Run scenarios, batching those with equal simulation settings and path; results in input order.

    progress, if given, is called with the number of arm-steps done since its last call.
    on_block, if given, is called while each batch runs with its traces, a TraceBlock of about
    block_steps steps at a time, so that a consumer (a recording) can work on them before the
    run ends; it does not need keep_traces. Neither changes the results.
    """
    results: list[ScenarioResult | None] = [None] * len(scenarios)
    key = lambda i: (scenarios[i].simulation, scenarios[i].path)  # noqa: E731
    order = sorted(range(len(scenarios)), key=lambda i: repr(key(i)))
    for _, members in groupby(order, key=key):
        indices = list(members)
        batch = BatchRun([scenarios[i] for i in indices], keep_traces=keep_traces)
        hand_over = None if on_block is None else _renumbered(on_block, indices)
        for i, result in zip(indices, batch.run(progress, on_block=hand_over, block_steps=block_steps),
                             strict=True):
            results[i] = result
    return [r for r in results if r is not None]


def _renumbered(on_block: BlockCallback, indices: list[int]) -> BlockCallback:
    """on_block for a batch of the scenarios `indices`: blocks name the scenarios by the caller's index."""
    def forward(block: TraceBlock) -> None:
        on_block(dataclasses.replace(block, scenarios=tuple(indices[i] for i in block.scenarios)))
    return forward


class BatchRun:
    """Scenarios sharing simulation settings and path, stepped together in one MuJoCo model."""

    def __init__(self, scenarios: list[Scenario], *, keep_traces: bool = False) -> None:
        settings, path = scenarios[0].simulation, scenarios[0].path
        if any(s.simulation != settings or s.path != path for s in scenarios):
            raise ValueError("a batch needs one simulation setting and one path")
        # Arms of one controller group are contiguous, so each controller works on a slice.
        self.order = sorted(range(len(scenarios)), key=lambda i: scenarios[i].controller_group)
        self.scenarios = [scenarios[i] for i in self.order]
        self.keep_traces = keep_traces
        self.settings = settings
        self.batch: BatchModel = build_batch(
            [_variant(s) for s in self.scenarios],
            timestep_s=settings.timestep_s,
            integrator=INTEGRATORS[settings.integrator],
        )
        self.kinematics = TwoLinkKinematics.from_model(self.batch.model, "arm0/")
        n_steps = settings.n_steps
        self.reference: JointReference = joint_reference(
            path, self.kinematics, np.arange(n_steps + 1) * settings.timestep_s
        )
        self._nominal: BatchModel | None = None
        self.controllers = self._controllers()

    def _controllers(self) -> list[tuple[slice, Controller]]:
        """One controller object per group of contiguous arms (same controller, same group key)."""
        groups: list[tuple[slice, Controller]] = []
        start = 0
        for _, members in groupby(self.scenarios, key=lambda s: s.controller_group):
            scenarios = list(members)
            arms = slice(start, start + len(scenarios))
            context = ControllerContext(
                n_arms=len(scenarios), n_joints=self.batch.n_joints, timestep_s=self.settings.timestep_s,
                kt=self.batch.motor_gear[arms], reference=self.reference,
                dynamics=functools.partial(self._dynamics_model, arms))
            controller = scenarios[0].controller_class([s.controller for s in scenarios], context)
            groups.append((arms, controller))
            start += len(scenarios)
        return groups

    def _dynamics_model(self, arms: slice, source: str) -> DynamicsModel:
        """The dynamics of the arms `arms` from source "plant" or "nominal", on an MjData of their own."""
        return DynamicsModel(self._dynamics_batch(source), arms)

    def _dynamics_batch(self, source: str) -> BatchModel:
        """The arms whose dynamics a controller computes: the plant, or the MJCF's nominal arm."""
        if source == "plant":
            return self.batch
        if source != "nominal":
            raise ValueError(f"unknown model source '{source}'")
        if self._nominal is None:
            self._nominal = build_batch(
                [ArmVariant() for _ in self.scenarios],
                timestep_s=self.settings.timestep_s,
                integrator=INTEGRATORS[self.settings.integrator],
            )
        return self._nominal

    def run(self, progress: ProgressCallback | None = None, *, on_block: BlockCallback | None = None,
            block_steps: int = BLOCK_STEPS) -> list[ScenarioResult]:
        """Step the batch to the end; results in the order the scenarios were given.

        The loop is written for throughput: every per-step array has a preallocated buffer, the
        divergence rules run per arm only when a whole-batch bound (max and min of the batch) says
        some arm may break them, and the track error is summed per block of steps. The results
        are the same, bit for bit, as evaluating each rule and sum step by step. Without traces,
        a batch whose arms have all diverged stops early. on_block: see `simulate` (the
        scenarios of its blocks are indices into this batch's list).
        """
        if block_steps < 1:
            raise ValueError("block_steps must be at least 1")
        model, batch, ref = self.batch.model, self.batch, self.reference
        n, h, n_steps = batch.n_arms, self.settings.timestep_s, self.settings.n_steps
        data = mujoco.MjData(model)
        q, qd = batch.reshape(data.qpos), batch.reshape(data.qvel)
        ctrl = batch.reshape(data.ctrl)
        if not np.array_equal(batch.torque_sensor_adr.ravel(), np.arange(batch.n_joints * n)):
            raise RuntimeError("torque sensors are not stored in arm order")
        sensor_torque = batch.reshape(data.sensordata)
        q[:] = ref.q[0]
        qd[:] = ref.qd[0]
        disturbances = DisturbanceSet([s.disturbances for s in self.scenarios], batch, data)
        disturbances.start()
        mujoco.mj_forward(model, data)

        qdd_measured = np.zeros((n, batch.n_joints))
        torque_measured = np.zeros((n, batch.n_joints))
        # The measurement of each controller: views of the buffers the loop refills in place.
        measured = [(arms, controller, Measurement(q[arms], qd[arms], qdd_measured[arms], torque_measured[arms]))
                    for arms, controller in self.controllers]
        last_qd = qd.copy()
        last_q = q.copy()
        frozen = np.zeros(n, dtype=bool)
        any_frozen = False
        diverged_step = np.full(n, -1)
        recorder = _TraceRecorder(n, n_steps, self.controllers) if self.keep_traces or on_block else None
        # After step k no divergence can cut rows before k (see TraceBlock): hand over rows up to k.
        handed, next_block = 0, block_steps if on_block is not None else -1
        if recorder:
            recorder.state(0, q, qd, np.zeros(n))
        per_step = disturbances.per_step
        current_high, current_low = np.zeros((n, batch.n_joints)), np.zeros((n, batch.n_joints))  # [A]
        tracking = _TrackError(self.kinematics, n)
        errors = _ErrorBlocks(n)
        ref_end_point = ref.end_point[:, :, None]  # (T+1, 2, 1): broadcasts over the arms
        reported = 0

        for k in range(n_steps):
            sample = ReferenceSample(ref.q[k], ref.qd[k], ref.qdd[k])
            for arms, controller, measurement in measured:
                ctrl[arms] = controller.currents(measurement, sample)
                if recorder:
                    recorder.signals(k, arms, controller)
            if any_frozen:
                ctrl[frozen] = 0.0
            if not (_max(ctrl, None) <= MAX_CURRENT_A and _min(ctrl, None) >= -MAX_CURRENT_A):  # NaN fails
                bad = diverged_current(ctrl) & ~frozen
                if bad.any():
                    self._freeze(bad, k, disturbances, q, qd, ctrl, last_q, frozen, diverged_step)
                    any_frozen = True
            np.maximum(current_high, ctrl, out=current_high)
            np.minimum(current_low, ctrl, out=current_low)
            for applier in per_step:
                applier.before_step(k, k * h)
            np.copyto(last_q, q)
            mujoco.mj_step(model, data)

            np.subtract(qd, last_qd, out=qdd_measured)
            qdd_measured /= h
            np.copyto(last_qd, qd)
            np.copyto(torque_measured, sensor_torque)
            error = tracking(q, ref_end_point[k + 1], errors.row())
            if any_frozen:
                error[frozen] = 0.0
            if not (_max(qd, None) <= MAX_JOINT_SPEED_RAD_S and _min(qd, None) >= -MAX_JOINT_SPEED_RAD_S
                    and _max(error, None) <= MAX_TRACK_ERROR_M):  # NaN fails; q not finite makes error NaN
                bad = diverged_state(qd, q, error) & ~frozen
                if bad.any():
                    self._freeze(bad, k + 1, disturbances, q, qd, ctrl, last_q, frozen, diverged_step)
                    any_frozen = True
                    error[frozen] = 0.0
                    if recorder is None and frozen.all():
                        break  # every arm is stopped: the rest would only step arms at rest
            errors.commit()
            if recorder:
                recorder.step(k, ctrl, torque_measured, q, qd, error)
                if k == next_block:
                    on_block(self._block(recorder, handed, k, k, diverged_step))  # type: ignore[misc]
                    handed, next_block = k, k + block_steps
            if progress is not None and (k + 1) % 1000 == 0:
                progress(1000 * n)
                reported += 1000 * n
        if progress is not None:
            progress(n_steps * n - reported)
        if on_block is not None and recorder is not None:
            on_block(self._block(recorder, handed, n_steps + 1, n_steps, diverged_step))
        peak = np.maximum(current_high, -current_low).max(axis=1)  # (n,) [A]
        return self._results(errors.accumulator(), diverged_step, peak, recorder if self.keep_traces else None)

    def _block(self, recorder: _TraceRecorder, start: int, states: int, inputs: int,
               diverged_step: np.ndarray) -> TraceBlock:
        """Rows start … states−1 of the state-like series and start … inputs−1 of the inputs."""
        h, ref = self.settings.timestep_s, self.reference
        s, i = slice(start, states), slice(start, inputs)
        return TraceBlock(
            start=start,
            scenarios=tuple(self.order),
            diverged_at_s=tuple(None if d < 0 else round(float(d * h), 9) for d in diverged_step),
            time_s=ref.time_s[s], q=recorder.q[s], qd=recorder.qd[s], q_desired=ref.q[s],
            end_point_desired=ref.end_point[s], error_m=recorder.error[s],
            current_a=recorder.current[i], torque_measured_nm=recorder.torque[i],
            disturbance_estimate_nm=recorder.estimate[i], inertia_estimate=recorder.inertia[i],
        )

    @staticmethod
    def _freeze(arms: np.ndarray, step: int, disturbances: DisturbanceSet, q: np.ndarray, qd: np.ndarray,
                current: np.ndarray, last_q: np.ndarray, frozen: np.ndarray, diverged_step: np.ndarray) -> None:
        """Stop the given arms for good: at rest at their last good pose, no current, no disturbance."""
        frozen |= arms
        diverged_step[arms] = step
        q[arms] = np.where(np.isfinite(last_q[arms]), last_q[arms], 0.0)
        qd[arms] = 0.0
        current[arms] = 0.0
        disturbances.freeze(arms)

    def _results(self, errors: ErrorAccumulator, diverged_step: np.ndarray, peak_current_a: np.ndarray,
                 recorder: _TraceRecorder | None) -> list[ScenarioResult]:
        h = self.settings.timestep_s
        sorted_results = []
        for arm, scenario in enumerate(self.scenarios):
            stable = diverged_step[arm] < 0
            traces = recorder.traces(arm, self.reference, self.kinematics) if recorder else None
            sorted_results.append(ScenarioResult(
                scenario=scenario,
                stable=bool(stable),
                diverged_at_s=None if stable else round(float(diverged_step[arm] * h), 9),
                metrics=errors.metrics(arm) if stable else None,
                peak_current_a=float(peak_current_a[arm]) if stable else None,
                traces=traces,
            ))
        results: list[ScenarioResult | None] = [None] * len(self.order)
        for position, original in enumerate(self.order):
            results[original] = sorted_results[position]
        return [r for r in results if r is not None]


class _TrackError:
    """Track error |p_desired − p(q)| (n,) [m] of a batch, with p(q) as `TwoLinkKinematics.end_point`.

    The same floating-point operations in the same order as the kinematics and the error formula,
    so the same bits; arm-major (2, n) buffers keep every numpy call on contiguous memory.
    """

    def __init__(self, kinematics: TwoLinkKinematics, n: int) -> None:
        self.angles = np.empty((2, n))  # rows: θ1, θ1 + θ2
        self.trig = np.empty((2, 2, n))  # [0] = l·cos, [1] = l·sin; [:, 0] of θ1 (l1), [:, 1] of θ12 (l2)
        self.offset = np.empty((2, n))  # end point, then its offset from the desired one, squared
        self.lengths = np.array([kinematics.l1, kinematics.l2])[:, None]  # (2, 1)
        self.base = np.array(kinematics.base, dtype=float)[:, None]  # (2, 1)

    def __call__(self, q: np.ndarray, desired: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Errors (n,) into out, for joint angles q (n, 2) and the desired end point (2, 1) [m]."""
        angles, trig, offset = self.angles, self.trig, self.offset
        np.copyto(angles[0], q[:, 0])
        np.add(q[:, 0], q[:, 1], out=angles[1])
        np.cos(angles, out=trig[0])
        np.sin(angles, out=trig[1])
        np.multiply(trig, self.lengths, out=trig)
        np.add(self.base, trig[:, 0], out=offset)  # base + l1 (cos θ1, sin θ1)
        np.add(offset, trig[:, 1], out=offset)  # + l2 (cos θ12, sin θ12): the end point
        np.subtract(offset, desired, out=offset)
        np.multiply(offset, offset, out=offset)
        np.add(offset[0], offset[1], out=out)
        return np.sqrt(out, out=out)


class _ErrorBlocks:
    """Track-error samples of n arms, written one row per step and summed per block of rows.

    Row 0 of each block holds the running sum, and `np.add.reduce` over axis 0 of a C-ordered
    (rows, >= 2 columns) array adds row after row, so the totals are those of adding each sample
    as it comes (`ErrorAccumulator.add`), bit for bit, at a fraction of the calls per step.
    """

    ROWS = 128

    def __init__(self, n: int) -> None:
        self.n = n
        width = max(n, 2)  # one column would make numpy sum along contiguous memory, pairwise
        self.samples = np.zeros((self.ROWS + 1, width))  # row 0: the running sum
        self.squares = np.zeros((self.ROWS + 1, width))  # row 0: the running sum of squares
        self.maximum = np.zeros(width)
        self.used = 0
        self.count = 0

    def row(self) -> np.ndarray:
        """The (n,) buffer for this step's sample."""
        return self.samples[self.used + 1, : self.n]

    def commit(self) -> None:
        """Count the row just written."""
        self.used += 1
        self.count += 1
        if self.used == self.ROWS:
            self._flush()

    def _flush(self) -> None:
        m = self.used
        if m == 0:
            return
        rows = self.samples[1 : m + 1]
        np.maximum(self.maximum, np.maximum.reduce(rows, axis=0), out=self.maximum)
        np.multiply(rows, rows, out=self.squares[1 : m + 1])
        for sums in (self.samples, self.squares):
            sums[0] = np.add.reduce(sums[: m + 1], axis=0)
        self.used = 0

    def accumulator(self) -> ErrorAccumulator:
        """The totals as an ErrorAccumulator."""
        self._flush()
        errors = ErrorAccumulator(self.n)
        errors.total[:] = self.samples[0, : self.n]
        errors.total_sq[:] = self.squares[0, : self.n]
        errors.maximum[:] = self.maximum[: self.n]
        errors.count = self.count
        return errors

def _variant(scenario: Scenario) -> ArmVariant:
    return ArmVariant(payload_mass_kg=scenario.payload_mass_kg, edits=scenario.disturbances)


class _TraceRecorder:
    """Preallocated per-step arrays of a batch, cut into per-scenario Traces at the end."""

    def __init__(self, n: int, n_steps: int, controllers: list[tuple[slice, Controller]]) -> None:
        self.q = np.zeros((n_steps + 1, n, 2))
        self.qd = np.zeros((n_steps + 1, n, 2))
        self.error = np.zeros((n_steps + 1, n))
        self.current = np.zeros((n_steps, n, 2))
        self.torque = np.zeros((n_steps, n, 2))
        self.estimate = np.full((n_steps, n, 2), np.nan)
        self.inertia = np.full((n_steps, n, 2), np.nan)
        self.has_signals = np.zeros(n, dtype=bool)
        for arms, controller in controllers:
            self.has_signals[arms] = bool(controller.signals_exposed)

    def state(self, k: int, q: np.ndarray, qd: np.ndarray, error: np.ndarray) -> None:
        self.q[k], self.qd[k], self.error[k] = q, qd, error

    def step(self, k: int, current: np.ndarray, torque_measured: np.ndarray, q: np.ndarray, qd: np.ndarray,
             error: np.ndarray) -> None:
        """Step k's inputs and the state it reached (k+1). The sensor read during step k is what it applied."""
        self.current[k], self.torque[k], self.q[k + 1], self.qd[k + 1], self.error[k + 1] = (
            current, torque_measured, q, qd, error)

    def signals(self, k: int, arms: slice, controller: Controller) -> None:
        """The signals the controller exposes after its call at step k."""
        signals = controller.signals
        if "disturbance_estimate_nm" in signals:
            self.estimate[k, arms] = signals["disturbance_estimate_nm"]
        if "inertia_estimate_kgm2" in signals:
            self.inertia[k, arms] = signals["inertia_estimate_kgm2"]

    def traces(self, arm: int, ref: JointReference, kinematics: TwoLinkKinematics) -> Traces:
        afc = self.has_signals[arm]
        return Traces(
            time_s=ref.time_s,
            q=self.q[:, arm],
            qd=self.qd[:, arm],
            q_desired=ref.q,
            end_point=kinematics.end_point(self.q[:, arm]),
            end_point_desired=ref.end_point,
            error_m=self.error[:, arm],
            current_a=self.current[:, arm],
            torque_measured_nm=self.torque[:, arm],
            disturbance_estimate_nm=self.estimate[:, arm] if afc else None,
            inertia_estimate=self.inertia[:, arm] if afc else None,
        )
