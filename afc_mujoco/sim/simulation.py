"""The simulation loop: steps a batch of independent scenarios together in one MuJoCo model.

Per step k (time t_k = k·h): read the sensors, let each controller compute motor currents from
the measurement and the reference at t_k, apply the disturbances, `mj_step`, then measure the
track error at t_{k+1}. A single run is a batch of one. Scenarios that share simulation settings
and path run in one batch; an arm that diverges (see `metrics`) is stopped and frozen at rest, and
the others go on exactly as if it were not there.

The loop is a per-step kernel (`_Kernel`: control, disturbances, `mj_step`, measurement, track
error, divergence rules, traces) and observers called after the steps they ask for (`StepObserver`:
streamed blocks, progress). The kernel runs on the numpy path (`_Kernel.step` per step) or as one
compiled loop over the same laws (`afc_mujoco.kernel.loop`), which returns to Python only at the
observers' steps, where an arm breaks a divergence rule (frozen here, by the same code) and for
sensor noise.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import groupby
from typing import Protocol

import mujoco
import numpy as np

from afc_mujoco.arms.model import ArmVariant, BatchModel, build_batch
from afc_mujoco.arms.path import JointReference
from afc_mujoco.arms.reference import arm_kinematics, closed_form_for
from afc_mujoco.controllers import Controller, ControllerContext, Measurement, ReferenceSample
from afc_mujoco.controllers.dynamics import DynamicsModel
from afc_mujoco.disturbances import DisturbanceSet
from afc_mujoco.errors import PartError
from afc_mujoco.kernel.law import HAVE_NUMBA, EngineError
from afc_mujoco.kernel.law import engine as choose_engine
from afc_mujoco.kernel.loop import (
    CHECK_CURRENT,
    CHECK_MOTION,
    CONTINUE,
    NEED_NOISE,
    LoopParts,
    prepared_loop,
)
from afc_mujoco.kernel.mujoco_c import timers_off
from afc_mujoco.kernel.steps import drive, read_sensors, state_within, within
from afc_mujoco.sensors.chain import SensorChain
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
from afc_mujoco.sim.traces import BlockCallback, TraceBlock, TraceRecorder, Traces
from afc_mujoco.sim.tracking import ErrorBlocks, SiteTrackError, TrackError, placed_site_track_error

ProgressCallback = Callable[[int], None]
BLOCK_STEPS = 1000  # steps per TraceBlock handed to on_block while a batch runs


@dataclass(frozen=True)
class ScenarioResult:
    """Outcome of one scenario: metrics are None when it diverged."""

    scenario: Scenario
    stable: bool
    diverged_at_s: float | None
    metrics: TrackingMetrics | None
    traces: Traces | None
    peak_current_a: float | None = None  # largest |motor current| over the run [A]; None when it diverged
    engine: str = field(default="", compare=False)  # the loop that ran it: compiled or numpy (the same numbers)


def simulate(
    scenarios: list[Scenario], *, keep_traces: bool = False, progress: ProgressCallback | None = None,
    on_block: BlockCallback | None = None, block_steps: int = BLOCK_STEPS, engine: str | None = None,
) -> list[ScenarioResult]:
    """Run scenarios, batching those with equal arm, simulation settings and path; results in input order.

    progress, if given, is called with the number of arm-steps done since its last call.
    on_block, if given, is called while each batch runs with its traces, a TraceBlock of about
    block_steps steps at a time, so that a consumer (a recording) can work on them before the
    run ends; it does not need keep_traces. Neither changes the results. engine: "auto", "compiled" or
    "numpy" (see `afc_mujoco.kernel.law.engine`; default: AFC_MUJOCO_ENGINE, else auto); the engines give
    the same numbers (tests/test_kernel.py).
    """
    results: list[ScenarioResult | None] = [None] * len(scenarios)
    key = lambda i: (scenarios[i].arm, scenarios[i].simulation, scenarios[i].path)  # noqa: E731
    order = sorted(range(len(scenarios)), key=lambda i: repr(key(i)))
    for _, members in groupby(order, key=key):
        indices = list(members)
        batch = BatchRun([scenarios[i] for i in indices], keep_traces=keep_traces, engine=engine)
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
    """Scenarios sharing arm, simulation settings and path, stepped together in one MuJoCo model."""

    def __init__(self, scenarios: list[Scenario], *, keep_traces: bool = False, engine: str | None = None) -> None:
        settings, path, arm = scenarios[0].simulation, scenarios[0].path, scenarios[0].arm
        if any(s.simulation != settings or s.path != path or s.arm != arm for s in scenarios):
            raise ValueError("a batch needs one arm, one simulation setting and one path")
        # Arms of one controller group are contiguous, so each controller works on a slice.
        self.order = sorted(range(len(scenarios)), key=lambda i: scenarios[i].controller_group)
        self.scenarios = [scenarios[i] for i in self.order]
        self.keep_traces = keep_traces
        self.engine = choose_engine(engine)  # asked for: auto, compiled or numpy
        self.engine_used = ""  # which one ran, once run: compiled or numpy
        self.settings = settings
        self.batch: BatchModel = build_batch(
            [_variant(s) for s in self.scenarios],
            timestep_s=settings.timestep_s,
            integrator=INTEGRATORS[settings.integrator],
            gravity_m_s2=settings.gravity_m_s2,
            arm=arm,
        )
        self.arm = arm
        self.end_points = arm_kinematics(arm).end_point
        self.reference: JointReference = scenarios[0].reference()
        self._nominal: BatchModel | None = None
        self.data = mujoco.MjData(self.batch.model)  # the simulated arms
        self.plant_dynamics: list[DynamicsModel] = []  # the controllers' dynamics of the plant's model
        self.controllers = self._controllers()

    def _controllers(self) -> list[tuple[slice, Controller]]:
        """One controller object per group of contiguous arms (same controller, same group key)."""
        groups: list[tuple[slice, Controller]] = []
        start = 0
        for _, members in groupby(self.scenarios, key=lambda s: s.controller_group):
            scenarios = list(members)
            arms = slice(start, start + len(scenarios))
            context = ControllerContext(
                n_arms=len(scenarios), n_joints=self.batch.n_joints, timestep_s=self.settings.control_period_s,
                kt=np.broadcast_to(self.arm.description.motor_gear, (len(scenarios), self.batch.n_joints)).copy(),
                reference=self.reference,
                dynamics=functools.partial(self._dynamics_model, arms))
            controller = scenarios[0].controller_class([s.controller for s in scenarios], context)
            groups.append((arms, controller))
            start += len(scenarios)
        return groups

    def _dynamics_model(self, arms: slice, source: str) -> DynamicsModel:
        """The dynamics of the arms `arms` from source "plant" or "nominal", on an MjData of their own."""
        if source != "plant":
            return DynamicsModel(self._dynamics_batch(source), arms)
        dynamics = DynamicsModel(self.batch, arms, plant=self.data)
        self.plant_dynamics.append(dynamics)
        return dynamics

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
                gravity_m_s2=self.settings.gravity_m_s2,
                arm=self.arm,
            )
        return self._nominal

    def run(self, progress: ProgressCallback | None = None, *, on_block: BlockCallback | None = None,
            block_steps: int = BLOCK_STEPS) -> list[ScenarioResult]:
        """Step the batch to the end; results in the order the scenarios were given.

        Without traces, a batch whose arms have all diverged stops early. on_block: see
        `simulate` (the scenarios of its blocks are indices into this batch's list).
        """
        if block_steps < 1:
            raise ValueError("block_steps must be at least 1")
        n, n_steps = self.batch.n_arms, self.settings.n_steps
        recorder = TraceRecorder(n, self.batch.n_joints, n_steps, self.controllers) if self.keep_traces or on_block else None
        kernel = _Kernel(self, recorder)
        self.engine_used = kernel.engine
        observers: list[StepObserver] = []
        if on_block is not None and recorder is not None:
            observers.append(_BlockStream(self, recorder, kernel, on_block, block_steps))
        if progress is not None:
            observers.append(_Progress(progress, n, n_steps))
        k = 0
        with timers_off():  # MuJoCo's profiling clock: nearly half of a small batch's step, read by nobody
            while k < n_steps:
                last = min([n_steps - 1, *(observer.next_call(k) for observer in observers)])
                if not kernel.run(k, last + 1):
                    break  # every arm is stopped: the rest would only step arms at rest
                for observer in observers:
                    observer.after_step(last)
                k = last + 1
        for observer in observers:
            observer.finish()
        return self._results(kernel.errors.accumulator(), kernel.diverged_step, kernel.peak_current(),
                             recorder if self.keep_traces else None)

    def block(self, recorder: TraceRecorder, start: int, states: int, inputs: int,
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
            acceleration_measured=recorder.seen_qdd[i], torque_seen_nm=recorder.seen_torque[i],
            acceleration_true=recorder.true_qdd[i], torque_true_nm=recorder.true_torque[i],
        )

    def _results(self, errors: ErrorAccumulator, diverged_step: np.ndarray, peak_current_a: np.ndarray,
                 recorder: TraceRecorder | None) -> list[ScenarioResult]:
        h = self.settings.timestep_s
        sorted_results = []
        for arm, scenario in enumerate(self.scenarios):
            stable = diverged_step[arm] < 0
            traces = recorder.traces(arm, self.reference, self.end_points, measured=not scenario.sensors.ideal) \
                if recorder else None
            sorted_results.append(ScenarioResult(
                scenario=scenario,
                stable=bool(stable),
                diverged_at_s=None if stable else round(float(diverged_step[arm] * h), 9),
                metrics=errors.metrics(arm) if stable else None,
                peak_current_a=float(peak_current_a[arm]) if stable else None,
                traces=traces,
                engine=self.engine_used,
            ))
        results: list[ScenarioResult | None] = [None] * len(self.order)
        for position, original in enumerate(self.order):
            results[original] = sorted_results[position]
        return [r for r in results if r is not None]


class _Kernel:
    """One batch's per-step work: control, disturbances, `mj_step`, measurement, error, divergence.

    Written for throughput: every per-step array has a preallocated buffer, the divergence rules
    run per arm only when a whole-batch bound (max and min of the batch) says some arm may break
    them, and the track error is summed per block of steps (`ErrorBlocks`). The results are the
    same, bit for bit, as evaluating each rule and sum step by step. `step(k)` is a closure over
    local variables (no attribute look-ups per step); it returns False once every arm is stopped
    and nothing records the rest.
    """

    def __init__(self, run: BatchRun, recorder: TraceRecorder | None) -> None:
        batch, ref = run.batch, run.reference
        model, n, nj, h = batch.model, batch.n_arms, batch.n_joints, run.settings.timestep_s
        data = run.data
        q, qd, ctrl = batch.reshape(data.qpos), batch.reshape(data.qvel), batch.reshape(data.ctrl)
        sensor_adr = batch.torque_sensor_adr.ravel().astype(np.int64)
        in_order = np.array_equal(sensor_adr, np.arange(nj * n))  # the sensors are the first, in arm order
        sensor_torque = batch.reshape(data.sensordata[: nj * n])
        q[:] = ref.q[0]
        qd[:] = ref.qd[0]
        disturbances = DisturbanceSet([s.disturbances for s in run.scenarios], batch, data)
        disturbances.start()
        mujoco.mj_forward(model, data)

        qdd_measured, torque_measured = np.zeros((n, nj)), np.zeros((n, nj))  # true Δq̇/T, the torque sensor
        substeps, period = run.settings.control_substeps, run.settings.control_period_s
        # What the controllers see: the true signals (ideal sensors), or the chain's measurement.
        # Either way, views of buffers the loop refills in place.
        ideal = all(s.sensors.ideal for s in run.scenarios)
        chain = None if ideal else SensorChain([s.sensors for s in run.scenarios], nj, period, q.copy(), qd.copy())
        seen = (q, qd, qdd_measured, torque_measured) if chain is None else (chain.q, chain.qd, chain.qdd, chain.torque)
        measured = [(arms, controller, Measurement(*(x[arms] for x in seen))) for arms, controller in run.controllers]
        self.chain = chain
        limits = np.array([[s.actuator.current_limit_a or np.inf] for s in run.scenarios])  # (n, 1) [A]
        low_limits = -limits
        limited = bool(np.isfinite(limits).any())
        commanded = [(arms, controller) for arms, controller in run.controllers if limited]
        # The current loop's lag, exact for a command held over each physics step: I ← I + β (I_cmd − I).
        lags = np.array([s.actuator.current_lag_s for s in run.scenarios])
        lagged = bool((lags > 0).any())
        beta = np.where(lags > 0, -np.expm1(-h / np.where(lags > 0, lags, 1.0)), 1.0)[:, None]  # (n, 1)
        no_lag = np.broadcast_to((lags == 0)[:, None], (n, nj)).copy()
        command = np.zeros((n, nj)) if lagged else ctrl  # what the controllers ask for [A]
        lag_step = np.zeros((n, nj))
        last_qd, last_q = qd.copy(), q.copy()
        self.q, self.qd, self.ctrl, self.torque_measured = q, qd, ctrl, torque_measured
        self.frozen = frozen = np.zeros(n, dtype=bool)
        self.diverged_step = diverged_step = np.full(n, -1)
        self.errors: ErrorBlocks | _Sums
        self.errors = errors = ErrorBlocks(n)
        self.error = np.zeros(n)  # the last step's track error (n,) [m]
        self.current_high, self.current_low = current_high, current_low = np.zeros((n, nj)), np.zeros((n, nj))
        per_step = disturbances.per_step
        closed = closed_form_for(run.arm, run.scenarios[0].followed)
        if closed is not None:
            tracking: TrackError | SiteTrackError = TrackError(closed, n)  # the two-link arm's fast path
            ref_end_point = ref.end_point[:, :2, None]  # (T+1, 2, 1): broadcasts over the arms
        else:
            tracking = SiteTrackError(model, data, batch.tip_site)
            ref_end_point = ref.end_point
        stop_when_all_frozen = recorder is None
        any_frozen = False
        delayed = [(a, int(model.actuator_history[a, 0])) for a in range(model.nu) if model.actuator_history[a, 0] > 0]

        def freeze(arms: np.ndarray, step: int) -> None:
            """Stop the given arms for good: at rest at their last good pose, no current, no disturbance."""
            nonlocal any_frozen
            any_frozen = True
            frozen[arms] = True
            diverged_step[arms] = step
            q[arms] = np.where(np.isfinite(last_q[arms]), last_q[arms], 0.0)
            qd[arms] = 0.0
            ctrl[arms] = 0.0
            command[arms] = 0.0
            for actuator, samples in delayed:  # a delayed drive would go on applying the currents it holds
                if arms[actuator // nj]:
                    mujoco.mj_initCtrlHistory(model, data, actuator, None, np.zeros((samples, 1)))
            disturbances.freeze(arms)

        def current_broke(k: int) -> None:
            """The command of instant k broke the current rule somewhere: stop the arms that broke it."""
            bad = diverged_current(command) & ~frozen
            if bad.any():
                freeze(bad, k)

        def state_broke(k: int, error: np.ndarray) -> bool:
            """The state after step k broke a rule somewhere: stop the arms that broke it (no error for them);
            False when every arm is stopped and nothing records the rest."""
            bad = diverged_state(qd, q, error) & ~frozen
            if bad.any():
                freeze(bad, k + 1)
                error[frozen] = 0.0
                if stop_when_all_frozen and frozen.all():
                    return False
            return True

        def step(k: int) -> bool:
            if k % substeps == 0:  # a control instant: the controllers run, their current is held
                if chain is not None:
                    chain.measure(k // substeps, q, qd, torque_measured)
                sample = ReferenceSample(ref.q[k], ref.qd[k], ref.qdd[k])
                for arms, controller, measurement in measured:
                    current = controller.currents(measurement, sample)
                    try:
                        command[arms] = current
                    except (TypeError, ValueError):  # a user's controller
                        raise PartError(f"the controller '{controller.name}' gave currents of shape "
                                        f"{np.shape(current)} where {command[arms].shape} (arms, joints) [A] were "
                                        "expected") from None
                if limited:  # the drive saturates, and tells each controller what it applies
                    np.clip(command, low_limits, limits, out=command)
                    for arms, controller in commanded:
                        controller.commanded(command[arms])
                if any_frozen:
                    command[frozen] = 0.0
                if not within(command, MAX_CURRENT_A):  # NaN fails
                    current_broke(k)
            drive(command, ctrl, lagged, lag_step, beta, no_lag, current_high, current_low)
            for applier in per_step:
                applier.before_step(k, k * h)
            np.copyto(last_q, q)
            mujoco.mj_step(model, data)

            # The torque read during step k (traced, seen at the next instant); Δq̇/T when a control period ends.
            read_sensors(k, substeps, period, in_order, sensor_torque, data.sensordata, sensor_adr, torque_measured,
                         qd, last_qd, qdd_measured)
            error = tracking(q, ref_end_point[k + 1], errors.row())
            if any_frozen:
                error[frozen] = 0.0
            if not state_within(qd, MAX_JOINT_SPEED_RAD_S, error, MAX_TRACK_ERROR_M):  # NaN fails (q too: error NaN)
                if not state_broke(k, error):
                    return False
            errors.commit()
            self.error = error
            return True

        recording = None if recorder is None else _Recording(recorder, self, run.controllers)
        if recorder is not None:
            recorder.state(0, q, qd, np.zeros(n))

        def run_numpy(k0: int, k1: int) -> bool:
            for k in range(k0, k1):
                if not step(k):
                    return False
                if recording is not None:
                    recording.after_step(k)
            return True

        self.run: Callable[[int, int], bool] = run_numpy
        self.engine = "numpy"
        if run.engine == "numpy":
            return
        # Split each control instant's mj_step around the controls where the controllers' H at the plant's
        # state can then be read from the plant (ideal sensors; no per-step change but applied forces).
        split = chain is None and bool(run.plant_dynamics) and all(a.forces_only for a in per_step)
        parts = _loop_parts(run, disturbances, tracking, recorder, measured=chain is not None,
                            split=run.settings.integrator if split else None)
        if isinstance(parts, str):
            if run.engine == "compiled":
                raise EngineError(f"this batch cannot run compiled: {parts}")
            return
        loop_parts, controller_arguments, commanded_arguments, signal_arrays, applier_arguments = parts
        for dynamics in run.plant_dynamics:
            dynamics.read_plant_inertia(split)
        sums = ErrorAccumulator(n)
        count = np.zeros(1, dtype=np.int64)
        error_buffer = np.zeros(n)
        self.error = error_buffer
        groups = np.array([[arms.start, arms.stop] for arms, _ in run.controllers], dtype=np.int64)
        trace_rows = () if recorder is None else recorder.rows
        estimate_rows = np.zeros((0, n, nj)) if recorder is None else recorder.estimate
        inertia_rows = np.zeros((0, n, nj)) if recorder is None else recorder.inertia
        state = (model._address, data._address, q, qd, ctrl, command, qdd_measured, torque_measured, last_qd, last_q,
                 ref.q, ref.qd, ref.qdd, ref_end_point, substeps, period, h, low_limits, limits, limited, lagged,
                 lag_step, beta, no_lag, current_high, current_low, in_order, sensor_torque, data.sensordata,
                 sensor_adr, frozen, error_buffer, sums.total, sums.total_sq,
                 sums.maximum, count, MAX_CURRENT_A, MAX_JOINT_SPEED_RAD_S, MAX_TRACK_ERROR_M)
        track_arguments = tracking.compiled()[1]
        if chain is None:
            chain_arguments: tuple[object, ...] = ()
            noise_state: tuple[object, ...] = ()
            measurement_rows: tuple[object, ...] = ()
        else:
            chain_arguments, noise_state = chain.arguments, chain.noise_state
            measurement_rows = (chain.true_qdd, chain.true_torque,
                                *(recorder.measurement_rows if recorder is not None else ()))
            if recorder is not None:
                recorder.has_chain = True
        seen_arrays = tuple(seen)
        arguments = (*controller_arguments, *commanded_arguments, *signal_arrays, *applier_arguments)
        loop = prepared_loop(loop_parts, 0, any_frozen, state, groups, trace_rows, estimate_rows, inertia_rows,
                             track_arguments, seen_arrays, chain_arguments, noise_state, measurement_rows, *arguments)

        def run_compiled(k0: int, k1: int) -> bool:
            """Steps k0 … k1 − 1 in the compiled loop; Python only where an arm breaks a divergence rule or the
            sensor chain needs noise."""
            phase, k = 0, k0
            while True:
                k, where = loop(k, k1, phase, any_frozen, state, groups, trace_rows, estimate_rows, inertia_rows,
                                track_arguments, seen_arrays, chain_arguments, noise_state, measurement_rows,
                                *arguments)
                if where == CONTINUE:
                    return True
                if where == NEED_NOISE:
                    chain.refill()  # type: ignore[union-attr]
                    phase = 0
                    continue
                if where == CHECK_CURRENT:
                    current_broke(k)
                    phase = 1
                else:
                    if where == CHECK_MOTION:  # found before the loop computed the state's track error
                        tracking(q, ref_end_point[k + 1], error_buffer)
                        if any_frozen:
                            error_buffer[frozen] = 0.0
                    if not state_broke(k, error_buffer):
                        return False
                    phase = 2

        def accumulator() -> ErrorAccumulator:
            sums.count = int(count[0])
            return sums

        self.run = run_compiled
        self.errors = _Sums(accumulator)
        self.engine = "compiled"

    def peak_current(self) -> np.ndarray:
        """Largest |motor current| of each arm over the steps run (n,) [A]."""
        return np.maximum(self.current_high, -self.current_low).max(axis=1)


@dataclass(frozen=True)
class _Sums:
    """The compiled loop's error sums, read as `ErrorBlocks.accumulator` reads its own."""

    accumulator: Callable[[], ErrorAccumulator]


LoopArguments = tuple[LoopParts, list[tuple[object, ...]], list[tuple[object, ...]], list[tuple[np.ndarray, ...]],
                      list[tuple[object, ...]]]


def _loop_parts(run: BatchRun, disturbances: DisturbanceSet, tracking: TrackError | SiteTrackError,
                recorder: TraceRecorder | None, *, measured: bool, split: str | None) -> LoopArguments | str:
    """The batch's parts as the compiled loop takes them, or why it cannot (a part without a compiled form).
    split: the integrator, where control instants split mj_step (`LoopParts.split`)."""
    if not HAVE_NUMBA:
        return "numba is not installed (pip install 'afc-mujoco[fast]')"
    currents, commanded, signals = [], [], []
    controller_arguments, commanded_arguments, signal_arrays = [], [], []
    for _, controller in run.controllers:
        form = controller.compiled()
        if form is None or not type(controller).has_compiled_form():
            return f"controller '{controller.name}' has no compiled form (it runs on the numpy path)"
        currents.append(form.currents)
        commanded.append(form.commanded)
        controller_arguments.append(form.arguments)
        commanded_arguments.append(form.commanded_arguments)
        exposed = ("disturbance_estimate_nm" in controller.signals, "inertia_estimate_kgm2" in controller.signals)
        signals.append(exposed)
        signal_arrays.append(tuple(controller.signals[name] for name, on in
                                   zip(("disturbance_estimate_nm", "inertia_estimate_kgm2"), exposed) if on))
    appliers, applier_arguments = [], []
    for applier in disturbances.per_step:
        compiled = applier.compiled()
        if compiled is None:
            return f"disturbance applier {type(applier).__name__} has no compiled form"
        appliers.append(compiled[0])
        applier_arguments.append(compiled[1])
    parts = LoopParts(currents=tuple(currents), commanded=tuple(commanded), appliers=tuple(appliers),
                      tracking=tracking.compiled()[0], traced=recorder is not None, signals=tuple(signals),
                      measured=measured, split=split,
                      placed=placed_site_track_error if isinstance(tracking, SiteTrackError) else None)
    return parts, controller_arguments, commanded_arguments, signal_arrays, applier_arguments


class StepObserver(Protocol):
    """Something the loop calls after step k (the state is t_{k+1}) where it asks to, and once at the end."""

    def next_call(self, k: int) -> int:
        """The first step k' >= k after which after_step must be called (the loop runs up to it untouched)."""
        ...

    def after_step(self, k: int) -> None: ...

    def finish(self) -> None: ...


class _Recording:
    """Writes each step's inputs, state and controller signals into the TraceRecorder (the numpy path)."""

    def __init__(self, recorder: TraceRecorder, kernel: _Kernel, controllers: list[tuple[slice, Controller]]) -> None:
        self.recorder, self.kernel, self.controllers = recorder, kernel, controllers

    def after_step(self, k: int) -> None:
        kernel, recorder = self.kernel, self.recorder
        for arms, controller in self.controllers:
            recorder.signals(k, arms, controller)
        if kernel.chain is not None:
            recorder.measurement(k, kernel.chain)
        recorder.step(k, kernel.ctrl, kernel.torque_measured, kernel.q, kernel.qd, kernel.error)


class _BlockStream:
    """Hands the recorded rows to on_block about every block_steps steps, and the rest at the end.

    After step k no divergence can cut rows before k (see TraceBlock): rows up to k are final.
    """

    def __init__(self, run: BatchRun, recorder: TraceRecorder, kernel: _Kernel, on_block: BlockCallback,
                 block_steps: int) -> None:
        self.run, self.recorder, self.kernel = run, recorder, kernel
        self.on_block, self.block_steps = on_block, block_steps
        self.handed, self.next_block = 0, block_steps

    def next_call(self, k: int) -> int:
        return self.next_block

    def after_step(self, k: int) -> None:
        if k == self.next_block:
            self.on_block(self.run.block(self.recorder, self.handed, k, k, self.kernel.diverged_step))
            self.handed, self.next_block = k, k + self.block_steps

    def finish(self) -> None:
        n_steps = self.run.settings.n_steps
        self.on_block(self.run.block(self.recorder, self.handed, n_steps + 1, n_steps, self.kernel.diverged_step))


class _Progress:
    """Reports arm-steps to the progress callback every 1000 steps, and the remainder at the end."""

    def __init__(self, progress: ProgressCallback, n_arms: int, n_steps: int) -> None:
        self.progress, self.n_arms, self.n_steps = progress, n_arms, n_steps
        self.reported = 0

    def next_call(self, k: int) -> int:
        return k + 999 - k % 1000

    def after_step(self, k: int) -> None:
        if (k + 1) % 1000 == 0:
            self.progress(1000 * self.n_arms)
            self.reported += 1000 * self.n_arms

    def finish(self) -> None:
        self.progress(self.n_steps * self.n_arms - self.reported)


def _variant(scenario: Scenario) -> ArmVariant:
    drive = () if scenario.actuator.ideal else (scenario.actuator,)
    return ArmVariant(payload_mass_kg=scenario.payload_mass_kg, edits=(*scenario.disturbances, *drive))
