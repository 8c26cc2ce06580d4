"""The independent check: the whole PD experiment re-simulated without MuJoCo and without the package.

The oracle integrates the closed-form two-link equations (tests/closed_form.py, typed in from the
paper) with scipy's DOP853 (explicit Runge-Kutta of order 8) at rtol 1e-11 over each 1 ms
zero-order-hold control interval, restarting the integrator at every interval so that the held
current (and the held harmonic force) are exactly piecewise constant. The motion within one
interval is smooth and non-stiff (the stiff PD loop is closed only at the sample instants; the
spring's own frequency is ~40 rad/s), so an explicit high-order method is the right tool; its
result does not change when rtol is tightened to 1e-13, and Radau agrees to 1e-15 rad.

The reference is the oracle's own law-of-cosines IK and J^-1 differentiation, not afc_mujoco.arms.path.
Conventions (afc_mujoco.sim.simulation): at t_k = k h the controller reads (q_k, q'_k) and the reference
at t_k; the PD torque Kp (qd - q) + Kd (qd' - q') is sent as current tau / Kt and held; the
harmonic force A sin(w t_k) along x is held over the step; the constant torque and the spring act
continuously. Track error e_k = |p_d(t_k) - p(q_k)| for k = 1..n.
"""

from __future__ import annotations

import math

import closed_form as cf
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from afc_mujoco.controllers import AFCGains, PDGains
from afc_mujoco.disturbances import ConstantTorque, HarmonicForce, Spring
from afc_mujoco.sim.scenario import Scenario, SimulationSettings
from afc_mujoco.sim.simulation import simulate

DURATION_S = 3.2  # > pi s: one full revolution of the circle
STEP_S = 0.001
KP, KD = 700.0, 2.5  # paper's PD gains [N m/rad], [N m s/rad]
QD_TOL = 1e-6  # [rad/s]

# name: (package disturbances, oracle parameters)
CASES = {
    "none": ((), {}),
    "torque": ((ConstantTorque(torque_nm=(10.0, 10.0)),), {"torque": (10.0, 10.0)}),
    "spring": ((Spring(stiffness_n_per_m=250.0, anchor_m=(0.25, 0.1)),), {"k": 250.0, "anchor": (0.25, 0.1)}),
    "harmonic": ((HarmonicForce(amplitude_n=15.0, frequency_rad_s=5.0),), {"amplitude": 15.0, "omega": 5.0}),
}


def _rhs(torque: tuple[float, float], k: float, anchor: tuple[float, float], fx: float):
    """q'' of the closed-form arm under joint torque `torque`, spring k to anchor, tip force (fx, 0)."""
    base11, s2, j2, _ = cf._terms(cf.M_PAYLOAD)
    l1, l2 = cf.L1, cf.L2

    def rhs(_t: float, y: np.ndarray) -> list[float]:
        q1, q2, w1, w2 = y
        c2, sn2 = math.cos(q2), math.sin(q2)
        h11 = base11 + 2 * l1 * s2 * c2
        h12 = j2 + l1 * s2 * c2
        h22 = j2
        h = l1 * s2 * sn2
        t1 = torque[0] + h * (2 * w1 * w2 + w2 * w2)
        t2 = torque[1] - h * w1 * w1
        if k or fx:
            c1, s1 = math.cos(q1), math.sin(q1)
            c12, s12 = math.cos(q1 + q2), math.sin(q1 + q2)
            px, py = l1 * c1 + l2 * c12, l1 * s1 + l2 * s12
            f_x = fx - k * (px - anchor[0])
            f_y = -k * (py - anchor[1])
            t1 += -py * f_x + px * f_y  # J^T F, first row: (-y, x) . F
            t2 += -l2 * s12 * f_x + l2 * c12 * f_y
        det = h11 * h22 - h12 * h12
        return [w1, w2, (h22 * t1 - h12 * t2) / det, (h11 * t2 - h12 * t1) / det]

    return rhs


def oracle_run(params: dict, duration_s: float = DURATION_S, h: float = STEP_S, afc: AFCGains | None = None):
    """Times (n+1,), joint angles and velocities (n+1, 2) at t_0..t_n, mean track error over k = 1..n.

    With `afc`, the arm is driven by the oracle's own AFC (paper eqs. 3-5): IN = c·diag(H) with H
    the closed form at the measured angles; Td* from the previous interval's motor torque and
    its measured acceleration (Δq'/h); no feed-forward unless afc.feedforward.
    """
    n = int(round(duration_s / h))
    t = np.arange(n + 1) * h
    q_ref, qd_ref, qdd_ref = cf.joint_reference(t)
    td = params.get("torque", (0.0, 0.0))
    k = params.get("k", 0.0)
    anchor = params.get("anchor", (0.25, 0.1))
    amplitude, omega = params.get("amplitude", 0.0), params.get("omega", 0.0)
    y = np.concatenate([q_ref[0], qd_ref[0]])  # start on the path with the path's velocity
    state = np.empty((n + 1, 4))
    state[0] = y
    last_motor, last_acceleration = np.zeros(2), np.zeros(2)  # nothing measured before the first step
    for i in range(n):
        if afc is None:
            tau = KP * (q_ref[i] - y[:2]) + KD * (qd_ref[i] - y[2:])
        else:
            qdd_command = afc.kp * (q_ref[i] - y[:2]) + afc.kd * (qd_ref[i] - y[2:])
            qdd_command = qdd_command + (qdd_ref[i] if afc.feedforward else 0.0)
            inertia = afc.c * np.diag(cf.inertia_matrix(y[1]))
            estimate = last_motor - inertia * last_acceleration
            tau = inertia * qdd_command + afc.kc * estimate
        motor = cf.KT * (tau / cf.KT)  # current tau/Kt through gear Kt
        fx = amplitude * math.sin(omega * t[i])  # held over [t_i, t_i+1]
        sol = solve_ivp(
            _rhs((motor[0] + td[0], motor[1] + td[1]), k, anchor, fx),
            (t[i], t[i + 1]), y, method="DOP853", rtol=1e-11, atol=1e-13,
        )
        assert sol.success
        last_acceleration = (sol.y[2:, -1] - y[2:]) / h
        last_motor = motor
        y = sol.y[:, -1]
        state[i + 1] = y
    q, qd = state[:, :2], state[:, 2:]
    p_desired = cf.circle(t)[0]
    error = np.linalg.norm(p_desired - cf.end_point(q), axis=1)
    return t, q, qd, float(error[1:].mean())


@pytest.fixture(scope="module", params=list(CASES))
def runs(request):
    name = request.param
    disturbances, params = CASES[name]
    scenario = Scenario(
        controller=PDGains(kp=KP, kd=KD),
        disturbances=disturbances,
        simulation=SimulationSettings(timestep_s=STEP_S, duration_s=DURATION_S),
    )
    (result,) = simulate([scenario], keep_traces=True)
    return name, result, oracle_run(params)


def test_duration_covers_a_revolution():
    assert DURATION_S > math.pi


def test_mean_track_error_matches_oracle(runs):
    """Within 1 % (the brief); measured agreement is <= 5e-10 relative, so also hold it to 1e-6."""
    name, result, (_, _, _, oracle_mean) = runs
    assert result.stable
    assert result.metrics.mean_error_m == pytest.approx(oracle_mean, rel=0.01), name
    assert result.metrics.mean_error_m == pytest.approx(oracle_mean, rel=1e-6), name


def test_joint_trajectory_matches_oracle(runs):
    """Measured max deviation: 1.2e-11 rad (torque), 1.0e-10 rad (spring), <5e-13 rad otherwise;
    velocities to 2.9e-8 rad/s (spring). A one-step lag of the harmonic force gives 3.6e-5 rad;
    a 1 % error in Kd fails it too."""
    name, result, (t, q, qd, _) = runs
    traces = result.traces
    np.testing.assert_allclose(traces.time_s, t, rtol=0, atol=1e-12)
    assert traces.q.shape == q.shape
    np.testing.assert_allclose(traces.q, q, rtol=0, atol=1e-6, err_msg=name)  # the brief's bound
    np.testing.assert_allclose(traces.q, q, rtol=0, atol=1e-8, err_msg=name)
    np.testing.assert_allclose(traces.qd, qd, rtol=0, atol=QD_TOL, err_msg=name)


def test_reported_error_series_matches_oracle_geometry(runs):
    """The package's error trace is |p_d(t_k) - p(q_k)| of its own q trace, by the oracle's FK."""
    name, result, (t, _, _, _) = runs
    traces = result.traces
    expected = np.linalg.norm(cf.circle(t)[0] - cf.end_point(traces.q), axis=1)
    np.testing.assert_allclose(traces.error_m[1:], expected[1:], rtol=1e-9, atol=1e-15, err_msg=name)
    assert result.metrics.mean_error_m == pytest.approx(expected[1:].mean(), rel=1e-12)
    assert result.metrics.max_error_m == pytest.approx(expected[1:].max(), rel=1e-12)
    assert result.metrics.rms_error_m == pytest.approx(np.sqrt(np.mean(expected[1:] ** 2)), rel=1e-12)


@pytest.mark.parametrize("name", list(CASES))
def test_afc_closed_loop_matches_oracle(name):
    """AFC at c = 0.8 under each disturbance: MuJoCo + AFCController against the oracle's own AFC.

    Measured: joint angles agree to 3.4e-9 rad (spring; <2e-11 otherwise), mean error to 4.3e-7
    relative. The spring case is the loosest: MuJoCo's RK4 against DOP853 on a continuous spring.
    """
    disturbances, params = CASES[name]
    gains = AFCGains(c=0.8)
    duration = 1.6  # half a revolution: AFC's fast loop makes each run costlier to check
    scenario = Scenario(controller=gains, disturbances=disturbances,
                        simulation=SimulationSettings(timestep_s=STEP_S, duration_s=duration))
    (result,) = simulate([scenario], keep_traces=True)
    _, q, _, oracle_mean = oracle_run(params, duration_s=duration, afc=gains)
    assert result.stable
    assert result.metrics.mean_error_m == pytest.approx(oracle_mean, rel=1e-5), name
    np.testing.assert_allclose(result.traces.q, q, rtol=0, atol=2e-8, err_msg=name)
