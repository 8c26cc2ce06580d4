"""The laws of the loop itself, between the parts: the drive, the sensors' reading, bounds, the traces.

The numpy path (`sim.simulation._Kernel.step`) calls them as the compiled loop does; `zero_rows` and
`add_errors` are the compiled loop's forms of a boolean-mask assignment and of `ErrorBlocks` (tested
equal, bit for bit, in tests/test_kernel.py).
"""

from __future__ import annotations

import numpy as np

from afc_mujoco.kernel.law import law, primitive


def _take_loop(source: np.ndarray, indices: np.ndarray, out: np.ndarray) -> None:
    flat = out.reshape(-1)
    for i in range(indices.size):
        flat[i] = source[indices[i]]


@primitive(_take_loop)
def take(source: np.ndarray, indices: np.ndarray, out: np.ndarray) -> None:
    """out.flat[i] = source[indices[i]]: a gather into a buffer (numpy: `np.take`; numba: a loop, no allocation)."""
    np.take(source, indices, out=out.reshape(-1))


def _take_rows_loop(source: np.ndarray, rows: np.ndarray, out: np.ndarray) -> None:
    for i in range(rows.size):
        out[i] = source[rows[i]]


@primitive(_take_rows_loop)
def take_rows(source: np.ndarray, rows: np.ndarray, out: np.ndarray) -> None:
    """out[i] = source[rows[i]] for 2-D arrays (numpy: `np.take` on axis 0; numba: a loop, no allocation)."""
    np.take(source, rows, axis=0, out=out)


@law
def zero_rows(values: np.ndarray, frozen: np.ndarray) -> None:
    """Zero the rows (n, ...) of the frozen arms."""
    for arm in range(values.shape[0]):
        if frozen[arm]:
            values[arm] = 0.0


@law
def same_values(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two (n, m) arrays hold the same values (False where one is NaN), with no temporary array."""
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            if a[i, j] != b[i, j]:
                return False
    return True


def _within_loop(values: np.ndarray, bound: float) -> bool:
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            if not abs(values[i, j]) <= bound:  # |v| ≤ b exactly when −b ≤ v ≤ b; False for NaN
                return False
    return True


@primitive(_within_loop)
def within(values: np.ndarray, bound: float) -> bool:
    """Whether every value of a 2-D array lies in [−bound, bound] (False where one is NaN; numpy: its maximum
    and minimum; numba: a loop that stops at the first value outside, no call per reduction)."""
    return bool(np.max(values) <= bound) and bool(np.min(values) >= -bound)


def _at_most_loop(values: np.ndarray, bound: float) -> bool:
    for i in range(values.size):
        if not values[i] <= bound:
            return False
    return True


@primitive(_at_most_loop)
def at_most(values: np.ndarray, bound: float) -> bool:
    """Whether every value of a 1-D array is at most bound (False where one is NaN; numpy: its maximum)."""
    return bool(np.max(values) <= bound)


def _widen_loop(high: np.ndarray, low: np.ndarray, values: np.ndarray) -> None:
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            v = values[i, j]
            if not (high[i, j] >= v or v != v):  # numpy's fmax(high, v): high, unless v is above it or high is NaN
                high[i, j] = v
            if not (low[i, j] <= v or v != v):
                low[i, j] = v


@primitive(_widen_loop)
def widen(high: np.ndarray, low: np.ndarray, values: np.ndarray) -> None:
    """Running peaks of a 2-D array, NaN skipped: high ← fmax(high, values), low ← fmin(low, values) (numpy: the
    two ufuncs; numba: one loop, one comparison each)."""
    np.fmax(high, values, high)
    np.fmin(low, values, low)


def _difference_quotient_loop(x: np.ndarray, last: np.ndarray, period: float, out: np.ndarray) -> None:
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            out[i, j] = (x[i, j] - last[i, j]) / period
            last[i, j] = x[i, j]


@primitive(_difference_quotient_loop)
def difference_quotient(x: np.ndarray, last: np.ndarray, period: float, out: np.ndarray) -> None:
    """(x − last) / period into out, then last ← x, for 2-D arrays (numpy: three calls; numba: one loop)."""
    np.subtract(x, last, out)
    np.divide(out, period, out)
    last[:, :] = x


def _cos_sin_loop(angles: np.ndarray, cos_out: np.ndarray, sin_out: np.ndarray) -> None:
    for i in range(angles.shape[0]):
        for j in range(angles.shape[1]):
            a = angles[i, j]
            cos_out[i, j] = np.cos(a)
            sin_out[i, j] = np.sin(a)


@primitive(_cos_sin_loop)
def cos_sin(angles: np.ndarray, cos_out: np.ndarray, sin_out: np.ndarray) -> None:
    """cos and sin of a 2-D array [rad] into two buffers (numpy: np.cos, np.sin; numba: one loop, which LLVM
    makes one libm sincos call per angle, the bits of cos and sin, tested)."""
    np.cos(angles, cos_out)
    np.sin(angles, sin_out)


@law
def drive(command: np.ndarray, ctrl: np.ndarray, lagged: bool, lag_step: np.ndarray, beta: np.ndarray,
          no_lag: np.ndarray, current_high: np.ndarray, current_low: np.ndarray) -> None:
    """The current I (ctrl) from the command: the current loop's lag I ← I + β (I_cmd − I), exact for a command
    held over the step, where lagged (no_lag (n, joints) True: I = I_cmd); then the running peaks of I."""
    if lagged:
        np.subtract(command, ctrl, lag_step)
        np.multiply(lag_step, beta, lag_step)
        np.add(ctrl, lag_step, ctrl)
        ctrl[:, :] = np.where(no_lag, command, ctrl)
    widen(current_high, current_low, ctrl)  # NaN skipped, but a NaN current freezes the arm (no peak)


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
        difference_quotient(qd, last_qd, period, qdd_measured)


FINITE = float(np.finfo(float).max)  # |x| within it: finite


@law
def motion_within(q: np.ndarray, qd: np.ndarray, max_speed: float) -> bool:
    """Whether every joint speed is within ±max_speed and every angle finite: the state's rules that need
    no end point (False for NaN)."""
    if within(qd, max_speed):  # (not `and`, as in state_within)
        return within(q, FINITE)
    return False


@law
def state_within(qd: np.ndarray, max_speed: float, error: np.ndarray, max_error: float) -> bool:
    """Whether every joint speed is within ±max_speed and every error at most max_error (False for NaN)."""
    if within(qd, max_speed):  # (not `and`: numba's SSA check warns of it in an inlined law)
        return at_most(error, max_error)
    return False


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


@law
def write_measurement(k: int, seen_qdd: np.ndarray, seen_torque: np.ndarray, true_qdd: np.ndarray,
                      true_torque: np.ndarray, seen_qdd_rows: np.ndarray, seen_torque_rows: np.ndarray,
                      true_qdd_rows: np.ndarray, true_torque_rows: np.ndarray) -> None:
    """What the controllers saw at step k through the sensor chain (held between instants), and the truth."""
    seen_qdd_rows[k] = seen_qdd
    seen_torque_rows[k] = seen_torque
    true_qdd_rows[k] = true_qdd
    true_torque_rows[k] = true_torque
