"""The controllers against independent physics: the controller's dynamics model against the closed form
and `mj_inverse`, CTC's identity with inverse dynamics, TDC's identity with AFC, the DOB's Q-filter
against its closed-form step response, PID's pole placement and integral action, and, for every
registered controller, determinism, parameter checking and blindness to the disturbance.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib.util
import inspect
import math
from pathlib import Path

import closed_form as cf
import mujoco
import numpy as np
import pytest
from helpers import controller_for

from afc_mujoco.arms.kinematics import TwoLinkKinematics
from afc_mujoco.arms.model import ArmVariant, arm_model_path, build_batch
from afc_mujoco.arms.path import CirclePath
from afc_mujoco.arms.reference import joint_reference
from afc_mujoco.controllers import (
    CONTROLLERS,
    AFCGains,
    CTCGains,
    DOBGains,
    Measurement,
    PIDGains,
    ReferenceSample,
    TDCGains,
)
from afc_mujoco.controllers.base import ControllerContext
from afc_mujoco.controllers.ctc import CTCController
from afc_mujoco.controllers.dob import DOBController, dob_torque, q_filter_gain
from afc_mujoco.controllers.dynamics import DynamicsModel
from afc_mujoco.controllers.pd import pd_torque
from afc_mujoco.controllers.pid import PIDController, pid_gains, pid_torque
from afc_mujoco.disturbances import (
    DISTURBANCES,
    ConstantTorque,
    Disturbance,
    DisturbanceSet,
    HarmonicForce,
    JointFriction,
    PayloadChange,
    Spring,
)
from afc_mujoco.errors import PartError
from afc_mujoco.parameters import parameters_of
from afc_mujoco.sim.scenario import Scenario, SimulationSettings
from afc_mujoco.sim.simulation import simulate

RK4 = mujoco.mjtIntegrator.mjINT_RK4
H_S = 0.001


def _settings(duration_s: float) -> SimulationSettings:
    return SimulationSettings(timestep_s=H_S, integrator="rk4", duration_s=duration_s)


def _single_arm(payload_kg: float | None = None) -> mujoco.MjModel:
    """The MJCF's one arm, compiled straight from the file (not through build_batch)."""
    spec = mujoco.MjSpec.from_file(str(arm_model_path()))
    if payload_kg is not None:
        spec.body("payload").mass = payload_kg
    return spec.compile()


def _mj_inverse(model: mujoco.MjModel, q, qd, qdd) -> np.ndarray:
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:], data.qacc[:] = q, qd, qdd
    mujoco.mj_inverse(model, data)
    return data.qfrc_inverse.copy()


def _random_states(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (n, 2))
    return q, rng.uniform(-3.0, 3.0, (n, 2)), rng.uniform(-50.0, 50.0, (n, 2))


# --- 1. the controller's dynamics model ----------------------------------------------------------

PAYLOADS = [None, 0.6, None, 0.0, 0.35]  # None: the MJCF's 0.1 kg


@pytest.fixture(scope="module")
def mixed_batch():
    return build_batch([ArmVariant(payload_mass_kg=p) for p in PAYLOADS], timestep_s=H_S, integrator=RK4)


def _payload(p: float | None) -> float:
    return cf.M_PAYLOAD if p is None else p


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mass_matrix_equals_closed_form(mixed_batch, seed):
    q, _, _ = _random_states(len(PAYLOADS), seed)
    h = DynamicsModel(mixed_batch, slice(None)).mass_matrix(q)
    for arm, p in enumerate(PAYLOADS):
        np.testing.assert_allclose(h[arm], cf.inertia_matrix(q[arm, 1], _payload(p)), rtol=1e-9, atol=0)
    np.testing.assert_array_equal(h, np.swapaxes(h, 1, 2))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bias_equals_closed_form_coriolis(mixed_batch, seed):
    """Horizontal arm: no gravity torque, the bias is C(q, q̇) q̇ alone."""
    q, qd, _ = _random_states(len(PAYLOADS), seed)
    bias = DynamicsModel(mixed_batch, slice(None)).bias(q, qd)
    for arm, p in enumerate(PAYLOADS):
        np.testing.assert_allclose(bias[arm], cf.coriolis(q[arm], qd[arm], _payload(p)), rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(DynamicsModel(mixed_batch, slice(None)).bias(q, np.zeros_like(qd)), 0.0,
                               rtol=0, atol=1e-15)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_inverse_dynamics_equals_mj_inverse_of_a_single_arm(mixed_batch, seed):
    """Against mj_inverse on a separate MjData of a one-arm model compiled from the file with that payload;
    and against the closed form H q̈ + c."""
    q, qd, qdd = _random_states(len(PAYLOADS), seed)
    tau = DynamicsModel(mixed_batch, slice(None)).inverse_dynamics(q, qd, qdd).copy()
    for arm, p in enumerate(PAYLOADS):
        expected = _mj_inverse(_single_arm(p), q[arm], qd[arm], qdd[arm])
        np.testing.assert_allclose(tau[arm], expected, rtol=0, atol=1e-12)
        closed = cf.inertia_matrix(q[arm, 1], _payload(p)) @ qdd[arm] + cf.coriolis(q[arm], qd[arm], _payload(p))
        np.testing.assert_allclose(tau[arm], closed, rtol=1e-9, atol=1e-12)


def test_dynamics_of_a_subset_of_arms(mixed_batch):
    """A controller driving arms 1..3 gets exactly their rows (arm 1 has the 0.6 kg payload)."""
    q, qd, qdd = _random_states(3, 5)
    part = DynamicsModel(mixed_batch, slice(1, 4))
    tau = part.inverse_dynamics(q, qd, qdd).copy()
    diag = part.inertia_diagonal(q).copy()
    h = part.mass_matrix(q).copy()
    assert tau.shape == (3, 2) and diag.shape == (3, 2) and h.shape == (3, 2, 2)
    for row, arm in enumerate(range(1, 4)):
        np.testing.assert_allclose(tau[row], _mj_inverse(_single_arm(PAYLOADS[arm]), q[row], qd[row], qdd[row]),
                                   rtol=0, atol=1e-12)
        np.testing.assert_array_equal(diag[row], np.diag(h[row]))
        full = np.zeros((2, 2))
        model = _single_arm(PAYLOADS[arm])
        data = mujoco.MjData(model)
        data.qpos[:] = q[row]
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full)
        np.testing.assert_allclose(h[row], full, rtol=1e-14, atol=1e-16)


def test_dynamics_model_excludes_springs_and_friction():
    """The controller's model is the rigid body: a spring tendon and joint friction in the arm's
    MJCF leave H, the bias and the inverse dynamics exactly as without them."""
    edits = (Spring(stiffness_n_per_m=900.0), JointFriction(coulomb_nm=2.0, viscous_nm_s_per_rad=3.0))
    plain = build_batch([ArmVariant()] * 2, timestep_s=H_S, integrator=RK4)
    disturbed = build_batch([ArmVariant(edits=edits)] * 2, timestep_s=H_S, integrator=RK4)
    assert disturbed.model.tendon_stiffness[disturbed.spring_tendon].min() == 900.0
    q, qd, qdd = _random_states(2, 9)
    a, b = DynamicsModel(plain, slice(None)), DynamicsModel(disturbed, slice(None))
    np.testing.assert_array_equal(a.mass_matrix(q), b.mass_matrix(q))
    np.testing.assert_array_equal(a.bias(q, qd), b.bias(q, qd))
    np.testing.assert_array_equal(a.inverse_dynamics(q, qd, qdd), b.inverse_dynamics(q, qd, qdd))


# --- 2. computed-torque control --------------------------------------------------------------------

INSTANTS = [0, 1, 137, 500, 785, 1571, 2400, 3141]  # steps of 1 ms along one revolution


def _path_reference(batch, steps):
    kinematics = TwoLinkKinematics.from_model(batch.model, "arm0/")
    return joint_reference(CirclePath(), kinematics, np.asarray(steps) * H_S)


@pytest.mark.parametrize(("payload", "model", "expected_payload"),
                         [(None, "plant", None), (0.6, "plant", 0.6), (0.6, "nominal", None)])
def test_ctc_torque_on_the_reference_is_mj_inverse_of_the_reference(payload, model, expected_payload):
    """With q = q_d and q̇ = q̇_d the outer loop gives θ̈ref = q̈_d, so Kt·I = H q̈_d + C q̇_d: mj_inverse
    of the reference motion, on the model the controller is told about (plant or the MJCF's)."""
    batch = build_batch([ArmVariant(payload_mass_kg=payload)], timestep_s=H_S, integrator=RK4)
    nominal = build_batch([ArmVariant()], timestep_s=H_S, integrator=RK4)
    ref = _path_reference(batch, INSTANTS)
    ctc = controller_for(CTCController, [CTCGains(model=model)], batch, reference=ref, nominal=nominal)
    oracle = _single_arm(expected_payload)
    other = _single_arm(0.6 if expected_payload is None else None)
    for k in range(len(INSTANTS)):
        m = Measurement(q=ref.q[k][None].copy(), qd=ref.qd[k][None].copy(),
                        qdd=np.full((1, 2), 7.0), torque=np.full((1, 2), -3.0))  # CTC ignores both
        torque = ctc.currents(m, ReferenceSample(ref.q[k], ref.qd[k], ref.qdd[k]))[0] * batch.motor_gear[0]
        expected = _mj_inverse(oracle, ref.q[k], ref.qd[k], ref.qdd[k])
        np.testing.assert_allclose(torque, expected, rtol=0, atol=1e-12, err_msg=str(INSTANTS[k]))
        # and it is not the other model's torque: the check can tell the payloads apart
        assert np.abs(torque - _mj_inverse(other, ref.q[k], ref.qd[k], ref.qdd[k])).max() > 1e-3


def test_ctc_with_the_exact_model_tracks_and_a_wrong_model_does_not():
    """Measured: mean error 2.5e-7 m with the exact model (the plant, or the nominal model when it is
    the plant); 5.9e-4 m with the nominal 0.1 kg model on a 0.6 kg arm (2300 times more)."""
    runs = simulate([
        Scenario(controller=CTCGains(), simulation=_settings(2.0)),
        Scenario(controller=CTCGains(model="plant"), payload_mass_kg=0.6, simulation=_settings(2.0)),
        Scenario(controller=CTCGains(model="nominal"), payload_mass_kg=0.6, simulation=_settings(2.0)),
    ])
    exact, exact_heavy, wrong = (r.metrics.mean_error_m for r in runs)
    assert all(r.stable for r in runs)
    assert exact < 1e-6 and exact_heavy < 1e-6
    assert wrong > 1e-4
    assert wrong > 500 * max(exact, exact_heavy)


# --- 3. TDC is AFC with feed-forward and Kc = 1 --------------------------------------------------

TDC_CASES = {
    "none": (),
    "torque": (ConstantTorque(),),
    "spring": (Spring(),),
    "harmonic": (HarmonicForce(),),
    "friction": (JointFriction(),),
    "all-paper": (ConstantTorque(torque_nm=(-4.0, 7.0)), Spring(anchor_m=(0.3, 0.0)), HarmonicForce()),
}


@pytest.mark.parametrize("name", list(TDC_CASES))
def test_tdc_is_afc_with_feedforward_and_full_kc(name):
    """TDC uses its own previous command, AFC the torque sensor, which reads Kt·(τ/Kt): the two runs
    differ by rounding only. Measured: max |Δq| <= 4.4e-16 rad, |ΔI| <= 1.2e-13 A over 1.5 s."""
    disturbances = TDC_CASES[name]
    kp, kd, c = 600.0, 450.0, 0.7
    tdc, afc, afc_no_ff = simulate([
        Scenario(controller=TDCGains(kp=kp, kd=kd, c=c), disturbances=disturbances, simulation=_settings(1.5)),
        Scenario(controller=AFCGains(kp=kp, kd=kd, c=c, kc=1.0, feedforward=True), disturbances=disturbances,
                 simulation=_settings(1.5)),
        Scenario(controller=AFCGains(kp=kp, kd=kd, c=c, kc=1.0, feedforward=False), disturbances=disturbances,
                 simulation=_settings(1.5)),
    ], keep_traces=True)
    assert tdc.stable and afc.stable
    np.testing.assert_allclose(tdc.traces.q, afc.traces.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tdc.traces.qd, afc.traces.qd, rtol=0, atol=1e-9)
    np.testing.assert_allclose(tdc.traces.current_a, afc.traces.current_a, rtol=0, atol=1e-9)
    np.testing.assert_allclose(tdc.traces.disturbance_estimate_nm, afc.traces.disturbance_estimate_nm,
                               rtol=0, atol=1e-9)
    assert tdc.metrics.mean_error_m == pytest.approx(afc.metrics.mean_error_m, rel=1e-9)
    # the comparison is sensitive: AFC without the feed-forward is a different controller
    assert np.abs(tdc.traces.q - afc_no_ff.traces.q).max() > 1e-6


# --- 4. disturbance observer ------------------------------------------------------------------------


def test_q_filter_gain_is_exact_discretisation():
    g = np.array([[1e-3, 1.0], [100.0, 1e4]])
    alpha = q_filter_gain(g, H_S)
    np.testing.assert_allclose(alpha, 1.0 - np.exp(-g * H_S), rtol=1e-9)  # 1 − exp loses digits at small g h
    x = g[0, 0] * H_S  # 1e-6: the series x − x²/2 + x³/6 is exact to 1e-24
    assert alpha[0, 0] == pytest.approx(x - x * x / 2 + x**3 / 6, rel=1e-15)  # expm1 keeps them
    assert q_filter_gain(np.array(1e6), H_S) == 1.0  # g h = 1000: α is exactly 1


def test_dob_law_closes_a_step_as_a_first_order_filter():
    """Feed dob_torque a plant whose torque not explained by M̄ θ̈ is 0 before and D from step 0 on:
    after k calls d̂ = D (1 − (1 − α)^k), and τ_k = M̄ θ̈ref + d̂_k; at k = 1/(g h) d̂ is 1 − 1/e = 63 %."""
    g, h = 100.0, H_S
    alpha = q_filter_gain(np.full((1, 2), g), h)
    diag_h = np.array([[0.12, 0.009]])
    c = np.full((1, 2), 0.8)
    m_bar = c * diag_h
    qdd_ref = np.array([[5.0, -7.0]])
    disturbance = np.array([[3.0, -2.0]])
    torque, estimate = np.zeros((1, 2)), np.zeros((1, 2))
    inertia, scratch = np.zeros((1, 2)), np.zeros((1, 2))
    for k in range(1, 61):
        qdd = (torque - disturbance) / m_bar  # τ_{k−1} − M̄ θ̈_{k−1} = D
        dob_torque(qdd_ref, qdd, diag_h, c, alpha, torque, inertia, estimate, scratch)
        expected = disturbance * (1.0 - (1.0 - alpha) ** k)
        np.testing.assert_allclose(estimate, expected, rtol=1e-12, atol=1e-14, err_msg=str(k))
        np.testing.assert_allclose(torque, m_bar * qdd_ref + expected, rtol=1e-12, atol=1e-14)
        np.testing.assert_array_equal(inertia, m_bar)
        if k == round(1.0 / (g * h)):
            np.testing.assert_allclose(estimate / disturbance, 1.0 - math.exp(-1.0), rtol=1e-12)
    np.testing.assert_allclose(estimate, disturbance * (1 - math.exp(-6.0)), rtol=1e-12)


def test_dob_controller_wires_the_law_to_its_own_previous_command():
    """The same step response through DOBController: M̄ = c·diag(H(q)) (closed form), τ_{k−1} its own
    previous command, and α from the cutoff and the control period."""
    batch = build_batch([ArmVariant()], timestep_s=H_S, integrator=RK4)
    g, c = 250.0, 0.9
    dob = controller_for(DOBController, [DOBGains(c=c, cutoff_rad_s=g, kp=300.0, kd=40.0)], batch)
    q = np.array([[0.2, 1.3]])
    m_bar = c * np.diag(cf.inertia_matrix(q[0, 1]))[None]
    disturbance = np.array([[-1.5, 0.4]])
    ref = ReferenceSample(q=np.array([0.25, 1.2]), qd=np.array([0.1, -0.3]), qdd=np.array([9.0, 9.0]))
    qdd_ref = 300.0 * (ref.q - q) + 40.0 * (ref.qd - 0.0)  # no feed-forward by default
    alpha = 1.0 - math.exp(-g * H_S)
    previous = np.zeros((1, 2))
    for k in range(1, 21):
        qdd = (previous - disturbance) / m_bar if k > 1 else np.zeros((1, 2))
        m = Measurement(q=q, qd=np.zeros((1, 2)), qdd=qdd, torque=np.full((1, 2), 99.0))  # no sensor used
        previous = dob.currents(m, ref).copy() * batch.motor_gear
        expected = disturbance * (1.0 - (1.0 - alpha) ** (k - 1))  # step 1 measures nothing yet
        np.testing.assert_allclose(dob.signals["disturbance_estimate_nm"], expected, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(previous, m_bar * qdd_ref + expected, rtol=1e-8)


@pytest.fixture(scope="module")
def dob_and_afc_under_torque():
    return simulate([
        Scenario(controller=DOBGains(c=0.8), disturbances=(ConstantTorque(),), simulation=_settings(0.6)),
        Scenario(controller=AFCGains(c=0.8), disturbances=(ConstantTorque(),), simulation=_settings(0.6)),
    ], keep_traces=True)


def test_dob_estimate_converges_to_afc_estimate(dob_and_afc_under_torque):
    """Both estimate −Td plus the lumped coupling. After 10 filter time constants (0.1 s at g = 100 rad/s)
    the DOB's d̂ is within 0.01 N m (0.1 %) of AFC's Td* (measured 1.3e-3 N m); one time constant in,
    it has closed about 63 % of the way (the filter lag is real)."""
    dob, afc = dob_and_afc_under_torque
    assert dob.stable and afc.stable
    t = dob.traces.time_s[:-1]
    d_hat, td_star = dob.traces.disturbance_estimate_nm, afc.traces.disturbance_estimate_nm
    late = t >= 0.1
    np.testing.assert_allclose(d_hat[late], td_star[late], rtol=0, atol=0.01)
    np.testing.assert_allclose(d_hat[late], -10.0, rtol=0, atol=0.05)
    k = round(1.0 / (100.0 * H_S))  # one time constant after the torque appears at step 0 (seen at k = 1)
    fraction = d_hat[k + 1] / -10.0
    assert fraction == pytest.approx(1.0 - math.exp(-1.0), abs=0.05)
    assert np.abs(td_star[k + 1] + 10.0).max() < 1.0  # AFC (α = 1) is already there


@pytest.mark.parametrize("feedforward", [False, True])
def test_dob_with_infinite_cutoff_is_afc(feedforward):
    """α = 1: d̂_k = τ_{k−1} − M̄ θ̈_{k−1}, AFC's Td* from its own command instead of the sensor.
    Measured max |Δq| 2.2e-16 rad over 1.5 s; at g = 3000 rad/s it is already 1.5e-4 rad."""
    disturbances = (ConstantTorque(), Spring(), HarmonicForce())
    dob, afc = simulate([
        Scenario(controller=DOBGains(c=0.8, cutoff_rad_s=1e6, feedforward=feedforward), disturbances=disturbances,
                 simulation=_settings(1.5)),
        Scenario(controller=AFCGains(c=0.8, kc=1.0, feedforward=feedforward), disturbances=disturbances,
                 simulation=_settings(1.5)),
    ], keep_traces=True)
    assert dob.stable and afc.stable
    np.testing.assert_allclose(dob.traces.q, afc.traces.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dob.traces.current_a, afc.traces.current_a, rtol=0, atol=1e-9)
    assert dob.metrics.mean_error_m == pytest.approx(afc.metrics.mean_error_m, rel=1e-9)


# --- 5. PID ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("bandwidth", [5.0, math.sqrt(750.0), 100.0])
@pytest.mark.parametrize("inertia", [0.009, 0.11, 2.0])
def test_pid_gains_place_a_triple_pole(bandwidth, inertia):
    """J s³ + Kd s² + Kp s + Ki = J (s + ω)³. The coefficients match to rounding; numpy.roots of a
    triple root is ill-conditioned (error ~ eps^(1/3) = 6e-6, measured <= 7.7e-6), so the roots are
    held to 5e-5 — a 1 % error in one gain would move them by several %."""
    kp, ki, kd = pid_gains(np.array(bandwidth), np.array(inertia))
    coefficients = np.array([inertia, kd, kp, ki], dtype=float)
    np.testing.assert_allclose(coefficients, inertia * np.poly([-bandwidth] * 3), rtol=1e-13)
    roots = np.roots(coefficients)
    np.testing.assert_allclose(roots, -bandwidth, rtol=5e-5)
    assert np.roots([inertia, 1.01 * kd, kp, ki]).real.max() / -bandwidth < 0.95  # sensitivity of the check


def test_pid_controller_tunes_on_the_start_pose():
    """J is diag(H) at the path's first pose (closed form); Ki·bound is the integral limit."""
    batch = build_batch([ArmVariant(payload_mass_kg=0.3), ArmVariant()], timestep_s=H_S, integrator=RK4)
    ref = _path_reference(batch, np.arange(3))
    gains = [PIDGains(bandwidth_rad_s=40.0, integral_limit_nm=7.0), PIDGains(bandwidth_rad_s=20.0)]
    pid = controller_for(PIDController, gains, batch, reference=ref)
    for arm, (payload, w) in enumerate([(0.3, 40.0), (cf.M_PAYLOAD, 20.0)]):
        j = np.diag(cf.inertia_matrix(ref.q[0, 1], payload))
        np.testing.assert_allclose(pid.kp[arm], 3 * w**2 * j, rtol=1e-9)
        np.testing.assert_allclose(pid.kd[arm], 3 * w * j, rtol=1e-9)
        np.testing.assert_allclose(pid.ki[arm], w**3 * j, rtol=1e-9)
        # (no numpy.roots here: the closed form's J differs from MuJoCo's by 1e-13, which a triple root
        # amplifies to (1e-13)^(1/3) = 5e-5; the coefficients above are the sharper check)
    np.testing.assert_allclose(pid.ki * pid.integral_bound, [[7.0, 7.0], [50.0, 50.0]], rtol=1e-12)


def test_pid_integral_is_clamped_and_unwinds_at_once():
    """Synthetic error e = +1 rad held for 5 s, then −1 rad: the integral is the rectangle sum e·h until
    |Ki ∫e| reaches the limit, never exceeds it, and when the error reverses it falls at once (no
    stored windup to unwind first)."""
    h, limit = H_S, 2.0
    kp, ki, kd = np.array([[300.0, 30.0]]), np.array([[40.0, 4.0]]), np.array([[3.0, 0.3]])
    bound = limit / ki
    integral, out, scratch = np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2))
    q_ref, qd_ref = np.zeros(2), np.zeros(2)
    e = 1.0
    q, qd = np.full((1, 2), -e), np.zeros((1, 2))
    saturated_at = np.ceil(bound / (e * h)).astype(int)  # steps to reach the clamp
    for k in range(1, 5001):
        tau = pid_torque(q, qd, q_ref, qd_ref, kp, ki, kd, integral, -bound, bound, h, out, scratch)
        assert np.all(np.abs(ki * integral) <= limit * (1 + 1e-12))
        unclamped = k * e * h
        np.testing.assert_allclose(integral, np.minimum(unclamped, bound), rtol=1e-9)
        np.testing.assert_allclose(tau, kp * e + ki * integral, rtol=1e-12)
    assert (saturated_at < 5000).all()
    np.testing.assert_allclose(ki * integral, limit, rtol=1e-12)
    q = np.full((1, 2), e)  # the error reverses
    for k in range(1, 11):
        pid_torque(q, qd, q_ref, qd_ref, kp, ki, kd, integral, -bound, bound, h, out, scratch)
        np.testing.assert_allclose(integral, bound - k * e * h, rtol=1e-9)


def test_pid_with_a_vanishing_integral_limit_is_pd():
    """With the integral clamped to ±1e-12 N m the PID law is the PD law to 1e-12 N m: the PD baseline
    of the next test has exactly the PID's Kp and Kd."""
    rng = np.random.default_rng(3)
    kp, ki, kd = rng.uniform(1, 100, (3, 2)), rng.uniform(1, 100, (3, 2)), rng.uniform(0.1, 10, (3, 2))
    integral, bound = np.zeros((3, 2)), 1e-12 / ki
    out, scratch, pd_out = np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((3, 2))
    for _ in range(100):
        q, qd = rng.normal(size=(3, 2)), rng.normal(size=(3, 2))
        q_ref, qd_ref = rng.normal(size=2), rng.normal(size=2)
        tau = pid_torque(q, qd, q_ref, qd_ref, kp, ki, kd, integral, -bound, bound, H_S, out, scratch)
        np.testing.assert_allclose(tau, pd_torque(q, qd, q_ref, qd_ref, kp, kd, pd_out, np.zeros((3, 2))),
                                   rtol=0, atol=2e-12)


def test_pid_rejects_a_constant_torque_that_pd_does_not():
    """10 N m on each joint, ω = 100 rad/s (at the default ω = 27 rad/s the elbow's Kp = 21 N m/rad lets the
    end point leave the path, > 5 cm, within 30 ms, before the integral catches up). Over the last 20 %
    of 3 s the PID's mean error is 5e-7 m, the same loop without integral action (same Kp, Kd) 8.6e-3 m.
    The PD's error is what Td/Kp predicts: its joint offset is the disturbance over the joint's Kp."""
    torque = ConstantTorque(torque_nm=(10.0, 10.0))
    pid, pd = simulate([
        Scenario(controller=PIDGains(bandwidth_rad_s=100.0), disturbances=(torque,), simulation=_settings(3.0)),
        Scenario(controller=PIDGains(bandwidth_rad_s=100.0, integral_limit_nm=1e-12), disturbances=(torque,),
                 simulation=_settings(3.0)),
    ], keep_traces=True)
    assert pid.stable and pd.stable
    n = len(pid.traces.error_m)
    last = slice(int(0.8 * n), None)
    pid_error, pd_error = pid.traces.error_m[last].mean(), pd.traces.error_m[last].mean()
    assert pd_error > 1e-3
    assert pid_error < 1e-3 * pd_error
    # PD's steady joint offset ≈ −Td/Kp per joint (measured ratio 1.011 and 1.0006: the path's slow motion)
    batch = build_batch([ArmVariant()], timestep_s=H_S, integrator=RK4)
    kp = 3 * 100.0**2 * np.diag(cf.inertia_matrix(_path_reference(batch, [0]).q[0, 1]))
    offset = (pd.traces.q_desired - pd.traces.q)[last].mean(axis=0)
    np.testing.assert_allclose(offset, -10.0 / kp, rtol=0.05)


def test_pid_at_default_tuning_cannot_hold_the_papers_torque():
    """Documents the limit of the tuning rule (measured: off the path at 0.03 s)."""
    (result,) = simulate([Scenario(controller=PIDGains(), disturbances=(ConstantTorque(),), simulation=_settings(0.5))])
    assert not result.stable and result.diverged_at_s < 0.1
    (quiet,) = simulate([Scenario(controller=PIDGains(), simulation=_settings(0.5))])
    assert quiet.stable and quiet.metrics.max_error_m < 1e-3


# --- 6. every registered controller --------------------------------------------------------------

CONTROLLER_CLASSES = list(CONTROLLERS)
DISTURBANCE_KINDS = list(DISTURBANCES)


def _default(kind: type[Disturbance]) -> Disturbance:
    """Default parameters; the payload change moved inside the 0.5 s run."""
    return kind(time_s=0.25) if kind is PayloadChange else kind()


def test_registries_hold_the_built_in_parts():
    assert {"afc", "pd", "pid", "ctc", "tdc", "dob"} <= set(CONTROLLERS.names())
    assert {"torque", "spring", "harmonic", "friction", "payload"} <= set(DISTURBANCES.names())
    for cls in CONTROLLER_CLASSES:
        assert cls.parameters.part == cls.name
        assert CONTROLLERS.get(cls.name) is cls


@pytest.mark.parametrize("cls", CONTROLLER_CLASSES, ids=lambda c: c.name)
@pytest.mark.parametrize("kind", DISTURBANCE_KINDS, ids=lambda k: k.name)
def test_every_controller_runs_every_disturbance_deterministically(cls, kind):
    scenario = Scenario(controller=cls.parameters(), disturbances=(_default(kind),), simulation=_settings(0.5))
    first, second = simulate([scenario], keep_traces=True)[0], simulate([scenario], keep_traces=True)[0]
    assert (first.stable, first.diverged_at_s, first.metrics) == (second.stable, second.diverged_at_s,
                                                                    second.metrics)
    for field in dataclasses.fields(first.traces):
        a, b = getattr(first.traces, field.name), getattr(second.traces, field.name)
        if a is None:
            assert b is None
        else:
            np.testing.assert_array_equal(a, b, err_msg=field.name)
    assert np.isfinite(first.traces.q).all()
    assert np.abs(first.traces.current_a).max() > 1e-3  # the controller acted


def _float_fields(cls) -> list[str]:
    return [info.name for info in parameters_of(cls.parameters) if info.kind == "float"]


@pytest.mark.parametrize("cls", CONTROLLER_CLASSES, ids=lambda c: c.name)
@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf])
def test_bad_parameter_names_the_controller_and_field(cls, bad):
    fields = _float_fields(cls)
    assert fields, cls
    for name in fields[:1] if bad == -1.0 else fields:  # every float: NaN and inf are never valid
        with pytest.raises(PartError) as error:
            cls.parameters(**{name: bad})
        assert f"{cls.name}.{name}" in str(error.value)
        assert "\n" not in str(error.value)


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
            found |= {f"{node.module}.{alias.name}" for alias in node.names}
    return found


def _afc_mujoco_imports(module_name: str) -> set[str]:
    """Every afc_mujoco module a module imports, transitively (by reading the source, not importing)."""
    seen, todo = set(), [module_name]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        spec = importlib.util.find_spec(name)
        if spec is None or spec.origin is None or not spec.origin.endswith(".py"):
            continue
        todo += [_module_of(imported) for imported in _imports(Path(spec.origin)) if imported.startswith("afc_mujoco")]
    return seen


def _module_of(dotted: str) -> str:
    """The module part of `package.module.Name`."""
    name = dotted
    while name:
        try:
            if importlib.util.find_spec(name) is not None:
                return name
        except (ImportError, ValueError):
            pass
        name = name.rpartition(".")[0]
    return dotted


@pytest.mark.parametrize("cls", CONTROLLER_CLASSES, ids=lambda c: c.name)
def test_controller_module_never_imports_the_disturbances_or_the_simulation(cls):
    reached = _afc_mujoco_imports(cls.__module__)
    assert cls.__module__ in reached and "afc_mujoco.controllers.base" in reached
    assert not [m for m in reached if m.startswith(("afc_mujoco.disturbances", "afc_mujoco.sim"))], reached
    # the check can fail: the simulation module does reach the disturbances
    assert any(m.startswith("afc_mujoco.disturbances") for m in _afc_mujoco_imports("afc_mujoco.sim.simulation"))


def test_controller_context_carries_no_disturbance():
    assert [f.name for f in dataclasses.fields(ControllerContext)] == [
        "n_arms", "n_joints", "timestep_s", "kt", "reference", "dynamics"]


@pytest.mark.parametrize("cls", CONTROLLER_CLASSES, ids=lambda c: c.name)
def test_controller_is_built_from_its_parameters_and_the_context_only(cls, monkeypatch):
    """Spy on the constructor while a batch with every disturbance runs: it gets its parameters and a
    ControllerContext, nothing else, and keeps no disturbance, DisturbanceSet or the simulation's MjData."""
    assert list(inspect.signature(cls.__init__).parameters) == ["self", "params", "context"]
    built = []
    original = cls.__init__

    def spy(self, *args, **kwargs):
        built.append((self, args, kwargs))
        original(self, *args, **kwargs)

    monkeypatch.setattr(cls, "__init__", spy)
    disturbances = tuple(_default(kind) for kind in DISTURBANCE_KINDS)
    simulate([Scenario(controller=cls.parameters(), disturbances=disturbances, simulation=_settings(0.05))])
    assert len(built) == 1
    controller, args, kwargs = built[0]
    assert not kwargs and len(args) == 2
    params, context = args
    assert [type(p) for p in params] == [cls.parameters] and type(context) is ControllerContext
    forbidden = (Disturbance, DisturbanceSet)
    for value in vars(controller).values():
        assert not isinstance(value, forbidden)
        if isinstance(value, DynamicsModel):  # it owns an MjData of its own, not the simulation's
            assert isinstance(value.data, mujoco.MjData)
            for inner in vars(value).values():
                assert not isinstance(inner, forbidden)
