"""Traces of a run: what a batch records per step, whole (`Traces`) or block by block (`TraceBlock`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from afc_mujoco.arms.path import JointReference
from afc_mujoco.controllers import Controller
from afc_mujoco.kernel.steps import write_measurement, write_trace
from afc_mujoco.sensors.chain import SensorChain


@dataclass(frozen=True)
class Traces:
    """Time series of one scenario. State-like series have n_steps+1 samples at t_0 … t_n;
    per-step inputs have n_steps samples at t_0 … t_{n-1} (held over the step)."""

    time_s: np.ndarray  # (T+1,)
    q: np.ndarray  # (T+1, joints) [rad]
    qd: np.ndarray  # (T+1, joints) [rad/s]
    q_desired: np.ndarray  # (T+1, joints) [rad]
    end_point: np.ndarray  # (T+1, 3) [m]
    end_point_desired: np.ndarray  # (T+1, 3) [m]
    error_m: np.ndarray  # (T+1,) [m]; sample 0 is the start, metrics use 1 … T
    current_a: np.ndarray  # (T, joints) [A]
    torque_measured_nm: np.ndarray  # (T, joints) [N m] the torque sensor read during each step
    disturbance_estimate_nm: np.ndarray | None  # (T, joints) the controller's Td*; None if it exposes none
    inertia_estimate: np.ndarray | None  # (T, joints) the controller's IN [kg m^2]; None if it exposes none
    acceleration_measured: np.ndarray | None = None  # (T, joints) [rad/s^2] what the controller saw; None: ideal sensors
    torque_seen_nm: np.ndarray | None = None  # (T, joints) [N m] the torque it saw; None: ideal sensors
    acceleration_true: np.ndarray | None = None  # (T, joints) [rad/s^2] what ideal sensors would have given it, alike
    torque_true_nm: np.ndarray | None = None  # (T, joints) [N m] likewise: the sensor's true reading at that instant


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
    q: np.ndarray  # (S, n, joints) [rad]
    qd: np.ndarray  # (S, n, joints) [rad/s]
    q_desired: np.ndarray  # (S, joints) [rad]
    end_point_desired: np.ndarray  # (S, 3) [m]
    error_m: np.ndarray  # (S, n) [m]
    current_a: np.ndarray  # (I, n, joints) [A]
    torque_measured_nm: np.ndarray  # (I, n, joints) [N m]
    disturbance_estimate_nm: np.ndarray  # (I, n, joints) the controllers' Td*; NaN where one exposes none
    inertia_estimate: np.ndarray  # (I, n, joints) the controllers' IN [kg m^2]; NaN where one exposes none
    acceleration_measured: np.ndarray  # (I, n, joints) [rad/s^2] what the controllers saw; NaN with ideal sensors
    torque_seen_nm: np.ndarray  # (I, n, joints) [N m] the joint torque they saw; NaN with ideal sensors
    acceleration_true: np.ndarray  # (I, n, joints) [rad/s^2] what ideal sensors would have shown; NaN likewise
    torque_true_nm: np.ndarray  # (I, n, joints) [N m] likewise


BlockCallback = Callable[[TraceBlock], None]


class TraceRecorder:
    """Preallocated per-step arrays of a batch, cut into per-scenario Traces at the end."""

    def __init__(self, n: int, n_joints: int, n_steps: int, controllers: list[tuple[slice, Controller]]) -> None:
        nj = n_joints
        self.q = np.zeros((n_steps + 1, n, nj))
        self.qd = np.zeros((n_steps + 1, n, nj))
        self.error = np.zeros((n_steps + 1, n))
        self.current = np.zeros((n_steps, n, nj))
        self.torque = np.zeros((n_steps, n, nj))
        self.estimate = np.full((n_steps, n, nj), np.nan)
        self.inertia = np.full((n_steps, n, nj), np.nan)
        self.seen_qdd = np.full((n_steps, n, nj), np.nan)  # the sensor chain's output, when there is one
        self.seen_torque = np.full((n_steps, n, nj), np.nan)
        self.true_qdd = np.full((n_steps, n, nj), np.nan)  # and the truth of the same instants
        self.true_torque = np.full((n_steps, n, nj), np.nan)
        self.has_chain = False
        self.rows = (self.current, self.torque, self.q, self.qd, self.error)  # what `write_trace` fills
        self.measurement_rows = (self.seen_qdd, self.seen_torque, self.true_qdd, self.true_torque)  # and `write_measurement`
        self.has_signals = np.zeros(n, dtype=bool)
        for arms, controller in controllers:
            self.has_signals[arms] = bool(controller.signals_exposed)

    def state(self, k: int, q: np.ndarray, qd: np.ndarray, error: np.ndarray) -> None:
        self.q[k], self.qd[k], self.error[k] = q, qd, error

    def step(self, k: int, current: np.ndarray, torque_measured: np.ndarray, q: np.ndarray, qd: np.ndarray,
             error: np.ndarray) -> None:
        """Step k's inputs and the state it reached (k+1). The sensor read during step k is what it applied."""
        write_trace(k, current, torque_measured, q, qd, error, *self.rows)

    def measurement(self, k: int, chain: SensorChain) -> None:
        """What the controllers saw at step k through the chain (held between instants), and the truth."""
        write_measurement(k, chain.qdd, chain.torque, chain.true_qdd, chain.true_torque, *self.measurement_rows)
        self.has_chain = True

    def signals(self, k: int, arms: slice, controller: Controller) -> None:
        """The signals the controller exposes after its call at step k."""
        signals = controller.signals
        if "disturbance_estimate_nm" in signals:
            self.estimate[k, arms] = signals["disturbance_estimate_nm"]
        if "inertia_estimate_kgm2" in signals:
            self.inertia[k, arms] = signals["inertia_estimate_kgm2"]

    def traces(self, arm: int, ref: JointReference, end_points: Callable[[np.ndarray], np.ndarray], *,
               measured: bool) -> Traces:
        """The traces of one arm; end_points: world end points (T, 3) of angles (T, joints); measured: whether
        its sensors are not ideal (what it saw differs from the truth)."""
        afc = self.has_signals[arm]
        return Traces(
            time_s=ref.time_s,
            q=self.q[:, arm],
            qd=self.qd[:, arm],
            q_desired=ref.q,
            end_point=end_points(self.q[:, arm]),
            end_point_desired=ref.end_point,
            error_m=self.error[:, arm],
            current_a=self.current[:, arm],
            torque_measured_nm=self.torque[:, arm],
            disturbance_estimate_nm=self.estimate[:, arm] if afc else None,
            inertia_estimate=self.inertia[:, arm] if afc else None,
            acceleration_measured=self.seen_qdd[:, arm] if measured and self.has_chain else None,
            torque_seen_nm=self.seen_torque[:, arm] if measured and self.has_chain else None,
            acceleration_true=self.true_qdd[:, arm] if measured and self.has_chain else None,
            torque_true_nm=self.true_torque[:, arm] if measured and self.has_chain else None,
        )
