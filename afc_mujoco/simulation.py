"""The simulation loop: steps a batch of independent scenarios together in one MuJoCo model.

Per step k (time t_k = k·h): read the sensors, let each controller compute motor currents from
the measurement and the reference at t_k, apply the disturbances, `mj_step`, then measure the
track error at t_{k+1}. A single run is a batch of one. Scenarios that share simulation settings
and path run in one batch; an arm that diverges (see `metrics`) is stopped and frozen at rest, and
the others go on exactly as if it were not there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from itertools import groupby

import mujoco
import numpy as np

from afc_mujoco.controllers import AFCController, AFCGains, Measurement, PDController, ReferenceSample
from afc_mujoco.disturbances import DisturbanceSet, Spring
from afc_mujoco.inertia import MujocoInertiaDiagonal
from afc_mujoco.kinematics import TwoLinkKinematics
from afc_mujoco.metrics import ErrorAccumulator, TrackingMetrics, diverged_current, diverged_state
from afc_mujoco.model import ArmVariant, BatchModel, build_batch
from afc_mujoco.path import JointReference, joint_reference
from afc_mujoco.scenario import INTEGRATORS, Scenario

ProgressCallback = Callable[[int], None]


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
    disturbance_estimate_nm: np.ndarray | None  # (T, 2) AFC's Td*; None for PD
    inertia_estimate: np.ndarray | None  # (T, 2) AFC's IN [kg m^2]; None for PD


@dataclass(frozen=True)
class ScenarioResult:
    """Outcome of one scenario: metrics are None when it diverged."""

    scenario: Scenario
    stable: bool
    diverged_at_s: float | None
    metrics: TrackingMetrics | None
    traces: Traces | None


def simulate(
    scenarios: list[Scenario], *, keep_traces: bool = False, progress: ProgressCallback | None = None
) -> list[ScenarioResult]:
    """Run scenarios, batching those with equal simulation settings and path; results in input order.

    progress, if given, is called with the number of arm-steps done since its last call.
    """
    results: list[ScenarioResult | None] = [None] * len(scenarios)
    key = lambda i: (scenarios[i].simulation, scenarios[i].path)  # noqa: E731
    order = sorted(range(len(scenarios)), key=lambda i: repr(key(i)))
    for _, members in groupby(order, key=key):
        indices = list(members)
        batch = BatchRun([scenarios[i] for i in indices], keep_traces=keep_traces)
        for i, result in zip(indices, batch.run(progress), strict=True):
            results[i] = result
    return [r for r in results if r is not None]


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
        self.disturbances = DisturbanceSet([s.disturbances for s in self.scenarios])
        self.controllers = self._controllers()

    def _controllers(self) -> list[tuple[slice, AFCController | PDController]]:
        kt = self.batch.motor_gear
        groups: list[tuple[slice, AFCController | PDController]] = []
        start = 0
        for (name, inertia_model), members in groupby(self.scenarios, key=lambda s: s.controller_group):
            gains = [s.controller for s in members]
            arms = slice(start, start + len(gains))
            if name == "afc":
                inertia = MujocoInertiaDiagonal(self._inertia_batch(inertia_model))
                afc_gains = [g for g in gains if isinstance(g, AFCGains)]
                groups.append((arms, AFCController(afc_gains, kt[arms], inertia)))
            else:
                groups.append((arms, PDController(gains, kt[arms])))  # type: ignore[arg-type]
            start += len(gains)
        return groups

    def _inertia_batch(self, inertia_model: str) -> BatchModel:
        """The arms whose H the controller believes in: the plant, or the MJCF's nominal arm."""
        if inertia_model == "plant":
            return self.batch
        return build_batch(
            [ArmVariant() for _ in self.scenarios],
            timestep_s=self.settings.timestep_s,
            integrator=INTEGRATORS[self.settings.integrator],
        )

    def run(self, progress: ProgressCallback | None = None) -> list[ScenarioResult]:
        """Step the batch to the end; results in the order the scenarios were given."""
        model, batch, ref = self.batch.model, self.batch, self.reference
        n, h, n_steps = batch.n_arms, self.settings.timestep_s, self.settings.n_steps
        data = mujoco.MjData(model)
        q, qd = batch.reshape(data.qpos), batch.reshape(data.qvel)
        ctrl, qfrc = batch.reshape(data.ctrl), batch.reshape(data.qfrc_applied)
        if not np.array_equal(batch.torque_sensor_adr.ravel(), np.arange(2 * n)):
            raise RuntimeError("torque sensors are not stored in arm order")
        sensor_torque = batch.reshape(data.sensordata)
        force = data.xfrc_applied[batch.payload_body]  # copy, written back each step
        q[:] = ref.q[0]
        qd[:] = ref.qd[0]
        qfrc[:] = self.disturbances.joint_torque_nm  # constant: MuJoCo keeps it between steps
        mujoco.mj_forward(model, data)

        qdd_measured = np.zeros((n, 2))
        torque_measured = np.zeros((n, 2))
        last_qd = qd.copy()
        last_q = q.copy()
        frozen = np.zeros(n, dtype=bool)
        diverged_step = np.full(n, -1)
        errors = ErrorAccumulator(n)
        recorder = _TraceRecorder(n, n_steps, self.controllers) if self.keep_traces else None
        if recorder:
            recorder.state(0, q, qd, np.zeros(n))
        current = np.zeros((n, 2))
        reported = 0

        for k in range(n_steps):
            sample = ReferenceSample(ref.q[k], ref.qd[k], ref.qdd[k])
            for arms, controller in self.controllers:
                measured = Measurement(q[arms], qd[arms], qdd_measured[arms], torque_measured[arms])
                if recorder and isinstance(controller, AFCController):
                    terms = controller.terms(measured, sample, arms)
                    recorder.afc(k, arms, terms)
                    current[arms] = terms.current
                else:
                    current[arms] = controller.currents(measured, sample, arms)
            current[frozen] = 0.0
            bad = diverged_current(current) & ~frozen
            if bad.any():
                self._freeze(bad, k, data, q, qd, current, last_q, frozen, diverged_step)
            ctrl[:] = current
            if self.disturbances.has_force:
                force[:, :2] = self.disturbances.end_point_force(k * h)
                data.xfrc_applied[batch.payload_body] = force
            last_q[:] = q
            mujoco.mj_step(model, data)

            np.subtract(qd, last_qd, out=qdd_measured)
            qdd_measured /= h
            last_qd[:] = qd
            torque_measured[:] = sensor_torque
            tip = self.kinematics.end_point(q)
            offset = tip - ref.end_point[k + 1]
            error = np.sqrt(np.einsum("ij,ij->i", offset, offset))
            bad = diverged_state(qd, q, error) & ~frozen
            if bad.any():
                self._freeze(bad, k + 1, data, q, qd, current, last_q, frozen, diverged_step)
            error[frozen] = 0.0
            errors.add(error)
            if recorder:
                recorder.inputs(k, current, torque_measured)
                recorder.state(k + 1, q, qd, error)
            if progress is not None and (k + 1) % 1000 == 0:
                progress(1000 * n)
                reported += 1000 * n
        if progress is not None:
            progress(n_steps * n - reported)
        return self._results(errors, diverged_step, recorder)

    def _freeze(self, arms: np.ndarray, step: int, data: mujoco.MjData, q: np.ndarray, qd: np.ndarray,
                current: np.ndarray, last_q: np.ndarray, frozen: np.ndarray, diverged_step: np.ndarray) -> None:
        """Stop the given arms for good: at rest at their last good pose, no current, no disturbance."""
        frozen |= arms
        diverged_step[arms] = step
        q[arms] = np.where(np.isfinite(last_q[arms]), last_q[arms], 0.0)
        qd[arms] = 0.0
        current[arms] = 0.0
        self.disturbances.force_amplitude[arms] = 0.0
        self.batch.reshape(data.qfrc_applied)[arms] = 0.0
        data.xfrc_applied[self.batch.payload_body[arms]] = 0.0
        self.batch.model.tendon_stiffness[np.flatnonzero(arms)] = 0.0

    def _results(self, errors: ErrorAccumulator, diverged_step: np.ndarray,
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
                traces=traces,
            ))
        results: list[ScenarioResult | None] = [None] * len(self.order)
        for position, original in enumerate(self.order):
            results[original] = sorted_results[position]
        return [r for r in results if r is not None]


def _variant(scenario: Scenario) -> ArmVariant:
    spring = next((d for d in scenario.disturbances if isinstance(d, Spring)), None)
    return ArmVariant(
        payload_mass_kg=scenario.payload_mass_kg,
        spring_stiffness_n_per_m=spring.stiffness_n_per_m if spring else 0.0,
        spring_anchor_m=spring.anchor_m if spring else (0.25, 0.1),
    )


class _TraceRecorder:
    """Preallocated per-step arrays of a batch, cut into per-scenario Traces at the end."""

    def __init__(self, n: int, n_steps: int, controllers: list[tuple[slice, object]]) -> None:
        self.q = np.zeros((n_steps + 1, n, 2))
        self.qd = np.zeros((n_steps + 1, n, 2))
        self.error = np.zeros((n_steps + 1, n))
        self.current = np.zeros((n_steps, n, 2))
        self.torque = np.zeros((n_steps, n, 2))
        self.estimate = np.full((n_steps, n, 2), np.nan)
        self.inertia = np.full((n_steps, n, 2), np.nan)
        self.is_afc = np.zeros(n, dtype=bool)
        for arms, controller in controllers:
            self.is_afc[arms] = isinstance(controller, AFCController)

    def state(self, k: int, q: np.ndarray, qd: np.ndarray, error: np.ndarray) -> None:
        self.q[k], self.qd[k], self.error[k] = q, qd, error

    def inputs(self, k: int, current: np.ndarray, torque_measured: np.ndarray) -> None:
        self.current[k] = current
        # The sensor read during step k is what step k applied.
        self.torque[k] = torque_measured

    def afc(self, k: int, arms: slice, terms: object) -> None:
        self.estimate[k, arms] = terms.disturbance_estimate  # type: ignore[attr-defined]
        self.inertia[k, arms] = terms.inertia  # type: ignore[attr-defined]

    def traces(self, arm: int, ref: JointReference, kinematics: TwoLinkKinematics) -> Traces:
        afc = self.is_afc[arm]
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
