"""The laws of the loop itself, between the parts: the drive, the sensors' reading, bounds, the traces.

Each mirrors one piece of `sim.simulation._Kernel.step` (the numpy path), operation for operation.
"""

from __future__ import annotations

import numpy as np

from afc_mujoco.kernel.law import law


@law
def zero_rows(values: np.ndarray, frozen: np.ndarray) -> None:
    """Zero the rows (n, ...) of the frozen arms."""
    for arm in range(values.shape[0]):
        if frozen[arm]:
            values[arm] = 0.0


@law
def within(values: np.ndarray, bound: float) -> bool:
    """Whether every value lies in [−bound, bound] (False for NaN)."""
    for value in values.flat:
        if not (value <= bound and value >= -bound):
            return False
    return True


@law
def drive(command: np.ndarray, ctrl: np.ndarray, lagged: bool, lag_step: np.ndarray, beta: np.ndarray,
          no_lag: np.ndarray, current_high: np.ndarray, current_low: np.ndarray) -> None:
    """The current loop's lag I ← I + β (I_cmd − I) (where lagged), then the running peaks of I."""
    if lagged:
        np.subtract(command, ctrl, lag_step)
        np.multiply(lag_step, beta, lag_step)
        np.add(ctrl, lag_step, ctrl)
        for arm in range(ctrl.shape[0]):
            if no_lag[arm, 0]:
                ctrl[arm, :] = command[arm, :]
    np.maximum(current_high, ctrl, current_high)
    np.minimum(current_low, ctrl, current_low)


@law
def read_sensors(k: int, substeps: int, period: float, in_order: bool, sensor_torque: np.ndarray,
                 sensordata: np.ndarray, sensor_adr: np.ndarray, torque_measured: np.ndarray, qd: np.ndarray,
                 last_qd: np.ndarray, qdd_measured: np.ndarray) -> None:
    """The torque sensors read during step k; at the end of a control period, Δq̇/T over it."""
    if in_order:
        torque_measured[:, :] = sensor_torque
    else:
        torque_measured.reshape(-1)[:] = sensordata[sensor_adr]
    if (k + 1) % substeps == 0:
        np.subtract(qd, last_qd, qdd_measured)
        np.divide(qdd_measured, period, qdd_measured)
        last_qd[:, :] = qd


@law
def state_within(qd: np.ndarray, max_speed: float, error: np.ndarray, max_error: float) -> bool:
    """Whether every joint speed is within ±max_speed and every error at most max_error (False for NaN)."""
    if not within(qd, max_speed):
        return False
    for value in error:
        if not value <= max_error:
            return False
    return True


@law
def add_errors(error: np.ndarray, total: np.ndarray, total_sq: np.ndarray, maximum: np.ndarray,
               count: np.ndarray) -> None:
    """One sample of the track error into its running sum, sum of squares and maximum (as `ErrorBlocks`)."""
    count[0] += 1
    for arm in range(error.size):
        e = error[arm]
        total[arm] += e
        total_sq[arm] += e * e
        if e > maximum[arm]:
            maximum[arm] = e


@law
def write_trace(k: int, ctrl: np.ndarray, torque_measured: np.ndarray, q: np.ndarray, qd: np.ndarray,
                error: np.ndarray, current_rows: np.ndarray, torque_rows: np.ndarray, q_rows: np.ndarray,
                qd_rows: np.ndarray, error_rows: np.ndarray) -> None:
    """Step k's inputs and the state it reached (row k + 1), as `TraceRecorder.step`."""
    current_rows[k] = ctrl
    torque_rows[k] = torque_measured
    q_rows[k + 1] = q
    qd_rows[k + 1] = qd
    error_rows[k + 1] = error
