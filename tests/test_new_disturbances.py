"""Joint friction and the payload change against independent physics.

Friction: MuJoCo's joint `damping` and `frictionloss` against the closed-form arm (tests/closed_form.py)
integrated by scipy's DOP853, against JointFriction.joint_torque, and in closed loop against the
equations of motion. Payload change: the inertia the simulated arm has after the change against a model
compiled with the new payload, and what the change does to a run. Batches: arms with and without these
disturbances do not see each other.
"""

from __future__ import annotations

import closed_form as cf
import mujoco
import numpy as np
import pytest
from helpers import assert_solo_results
from scipy.integrate import solve_ivp

import afc_mujoco.disturbances.payload as payload_module
from afc_mujoco.arms.kinematics import TwoLinkKinematics
from afc_mujoco.arms.model import ArmVariant, build_batch
from afc_mujoco.controllers import AFCGains, CTCGains, DOBGains, PDGains, PIDGains, TDCGains
from afc_mujoco.controllers.dynamics import DynamicsModel
from afc_mujoco.disturbances import ConstantTorque, HarmonicForce, JointFriction, PayloadChange, Spring
from afc_mujoco.sim.scenario import Scenario, SimulationSettings
from afc_mujoco.sim.simulation import simulate

RK4 = mujoco.mjtIntegrator.mjINT_RK4
H_S = 0.001
KINEMATICS = TwoLinkKinematics(l1=cf.L1, l2=cf.L2)


def _settings(duration_s: float) -> SimulationSettings:
    return SimulationSettings(timestep_s=H_S, integrator="rk4", duration_s=duration_s)


def _free_run(friction: JointFriction, q0, qd0, duration_s: float, h: float = H_S):
    """MuJoCo: one arm with the friction, no motor current, from (q0, q̇0); states at every step."""
    batch = build_batch([ArmVariant(edits=(friction,))], timestep_s=h, integrator=RK4)
    model, data = batch.model, mujoco.MjData(batch.model)
    data.qpos[:], data.qvel[:] = q0, qd0
    q, qd = [data.qpos.copy()], [data.qvel.copy()]
    for _ in range(int(round(duration_s / h))):
        mujoco.mj_step(model, data)
        q.append(data.qpos.copy())
        qd.append(data.qvel.copy())
    return np.array(q), np.array(qd)


def _oracle(q0, qd0, viscous: float, coulomb: float, duration_s: float, h: float = H_S):
    """Closed form H q̈ + c = −b q̇ − F sign(q̇0), DOP853 at rtol 1e-12 (the sign is held: callers check
    that no velocity changes sign)."""
    sign = np.sign(qd0)

    def rhs(_t, y):
        q, w = y[:2], y[2:]
        tau = -viscous * w - coulomb * sign
        return np.concatenate([w, np.linalg.solve(cf.inertia_matrix(q[1]), tau - cf.coriolis(q, w))])

    t = np.arange(int(round(duration_s / h)) + 1) * h
    sol = solve_ivp(rhs, (0.0, t[-1]), np.concatenate([q0, qd0]), method="DOP853", rtol=1e-12, atol=1e-14,
                    t_eval=t)
    assert sol.success
    return sol.y[:2].T, sol.y[2:].T


# --- friction, free arm ------------------------------------------------------------------------------

Q0 = np.array([0.3, 1.2])


def test_viscous_friction_matches_the_closed_form_integration():
    """b = 0.5 N m s/rad, q̇0 = (2, −3) rad/s, 0.2 s: the velocities fall by 1.5 and 3.1 rad/s. MuJoCo's RK4
    agrees with DOP853 to 3.3e-9 rad (2.6e-7 rad/s), and halving the step divides the difference by 16.5:
    it is RK4's own fourth-order error, not a model difference (a 1 % error in b would leave 0.03 rad/s)."""
    qd0 = np.array([2.0, -3.0])
    friction = JointFriction(coulomb_nm=0.0, viscous_nm_s_per_rad=0.5)
    differences = []
    for h in (H_S, H_S / 2):
        q, qd = _free_run(friction, Q0, qd0, 0.2, h)
        q_oracle, qd_oracle = _oracle(Q0, qd0, 0.5, 0.0, 0.2, h)
        differences.append(np.abs(q - q_oracle).max())
        if h == H_S:
            np.testing.assert_allclose(q, q_oracle, rtol=0, atol=1e-8)
            np.testing.assert_allclose(qd, qd_oracle, rtol=0, atol=1e-6)
            assert np.abs(qd[-1] - qd0).min() > 1.0  # the damping really acted
    assert 12.0 < differences[0] / differences[1] < 20.0  # 2^4 = 16


@pytest.mark.parametrize(("coulomb", "qd0"), [
    (0.5, (-3.0, -4.0)), (0.1, (2.0, 3.0)), (0.1, (3.0, -4.0)), (0.05, (1.0, 1.0)),
])
def test_coulomb_friction_matches_the_closed_form_while_sliding(coulomb, qd0):
    """While both joints slide, MuJoCo's friction constraint saturates at exactly F: the trajectory is the
    closed form's with −F sign(q̇) to 5e-11 rad over 50 ms (measured), far inside a few %."""
    qd0 = np.array(qd0)
    friction = JointFriction(coulomb_nm=coulomb, viscous_nm_s_per_rad=0.0)
    q, qd = _free_run(friction, Q0, qd0, 0.05)
    q_oracle, qd_oracle = _oracle(Q0, qd0, 0.0, coulomb, 0.05)
    assert (np.sign(qd) == np.sign(qd0)).all() and (np.sign(qd_oracle) == np.sign(qd0)).all()
    np.testing.assert_allclose(q, q_oracle, rtol=0, atol=1e-9)
    np.testing.assert_allclose(qd, qd_oracle, rtol=0, atol=1e-8)
    # the friction changed the motion measurably: without it the velocities would differ by
    q_free, qd_free = _oracle(Q0, qd0, 0.0, 0.0, 0.05)
    assert np.abs(qd_free[-1] - qd_oracle[-1]).max() > 1e3 * 1e-8


def _forces(friction: JointFriction, q, qd, current=(0.0, 0.0)):
    batch = build_batch([ArmVariant(edits=(friction,))], timestep_s=H_S, integrator=RK4)
    model, data = batch.model, mujoco.MjData(batch.model)
    data.qpos[:], data.qvel[:], data.ctrl[:] = q, qd, current
    mujoco.mj_forward(model, data)
    return data.qfrc_passive.copy(), data.qfrc_constraint.copy()


@pytest.mark.parametrize("qd", [(1.0, 1.0), (-3.0, -4.0), (2.0, 3.0), (1.5, -3.0)])
@pytest.mark.parametrize("drive_a", [0.0, 5.0])
def test_friction_joint_torque_is_what_mujoco_applies_while_sliding(qd, drive_a):
    """JointFriction.joint_torque (the recorded truth Td) = MuJoCo's damping (qfrc_passive) plus its
    friction-loss force (qfrc_constraint), to 1e-12 N m, for sliding joints that no torque brakes hard
    (no current, or a current along the motion)."""
    friction = JointFriction(coulomb_nm=0.4, viscous_nm_s_per_rad=0.3)
    q, qd = np.array([0.7, 2.1]), np.array(qd)
    passive, constraint = _forces(friction, q, qd, drive_a * np.sign(qd))
    np.testing.assert_allclose(passive, -0.3 * qd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(constraint, -0.4 * np.sign(qd), rtol=0, atol=1e-12)
    truth = friction.joint_torque(KINEMATICS, q[None], qd[None], np.zeros(1))[0]
    np.testing.assert_allclose(truth, passive + constraint, rtol=0, atol=1e-12)
    np.testing.assert_allclose(truth, -0.3 * qd - 0.4 * np.sign(qd), rtol=0, atol=0)


def test_friction_loss_is_a_constraint_on_acceleration_not_coulomb_friction():
    """MuJoCo's friction loss bounds by ±F the force that pulls the joint's acceleration to a_ref = −q̇/(d τ)
    (solref τ = 0.02 s, d = 0.95: 105 s^-1 times q̇). When the other forces brake the joint harder than
    a_ref, it pushes *along* the velocity: here the elbow slides at +1 rad/s, −10 A brakes it
    (unconstrained q̈ = −345 rad/s², a_ref = −105), and the friction force is +F, where Coulomb friction
    (and the recorded truth −F sign(q̇)) is −F. In tracking the accelerations are far below 105 s^-1 · q̇
    (the closed-loop test below); a hard stop is where the two part."""
    friction = JointFriction(coulomb_nm=0.4, viscous_nm_s_per_rad=0.0)
    q, qd = np.array([0.7, 2.1]), np.array([1.0, 1.0])
    _, constraint = _forces(friction, q, qd, (20.0, -10.0))
    np.testing.assert_allclose(constraint, [-0.4, +0.4], rtol=0, atol=1e-12)
    truth = friction.joint_torque(KINEMATICS, q[None], qd[None], np.zeros(1))[0]
    assert truth[1] == -0.4


def test_coulomb_friction_is_smoothed_near_zero_speed():
    """MuJoCo's friction loss is a soft constraint: below a band of speeds it acts as a steep damper, less
    than F. Measured at F = 0.5 N m, 1 ms, no motor torque, both joints at the same speed: 1.9e-5 F
    (shoulder) at 1e-6 rad/s; at 0.1 rad/s the shoulder has F, the elbow a quarter of it; at 1 rad/s both
    have F. The recorded truth −F sign(q̇) overstates it there."""
    friction = JointFriction(coulomb_nm=0.5, viscous_nm_s_per_rad=0.0)
    _, slow = _forces(friction, Q0, np.array([1e-6, 1e-6]))
    _, fast = _forces(friction, Q0, np.array([1.0, 1.0]))
    assert np.all(np.abs(slow) < 1e-3 * 0.5) and np.all(slow < 0)
    np.testing.assert_allclose(fast, -0.5, rtol=0, atol=1e-12)


def _step_balance(traces, friction: JointFriction):
    """(sensor torque + friction truth) − (H q̈ + c) over each step, q̈ = Δq̇/h, state at the midpoint."""
    n = len(traces.current_a)
    k = np.arange(1, n + 1)
    qdd = (traces.qd[k] - traces.qd[k - 1]) / H_S
    q_mid = 0.5 * (traces.q[k] + traces.q[k - 1])
    qd_mid = 0.5 * (traces.qd[k] + traces.qd[k - 1])
    applied = traces.torque_measured_nm[k - 1] + friction.joint_torque(KINEMATICS, q_mid, qd_mid, traces.time_s[k - 1])
    inertial = np.einsum("kij,kj->ki", cf.inertia_matrix(q_mid[:, 1]), qdd) + cf.coriolis(q_mid, qd_mid)
    return traces.time_s[k], applied - inertial, qd_mid


@pytest.mark.parametrize("gains", [PDGains(), AFCGains()], ids=["pd", "afc"])
def test_closed_loop_with_friction_obeys_the_equations_of_motion(gains):
    """Viscous only: the balance holds at every step to the midpoint rule's O(h²) (measured 1.3e-4 N m,
    6.6e-6 after 0.5 s). Coulomb + viscous: wherever a joint slides faster than 0.3 rad/s it holds on
    that joint to 5e-5 N m (measured 1.1e-5; a 1 % error in F would leave 5e-3); near the joints' reversals it does not (the smoothing)."""
    viscous = JointFriction(coulomb_nm=0.0, viscous_nm_s_per_rad=0.5)
    both = JointFriction()
    runs = simulate([Scenario(controller=gains, disturbances=(viscous,), simulation=_settings(3.2)),
                     Scenario(controller=gains, disturbances=(both,), simulation=_settings(3.2))], keep_traces=True)
    assert all(r.stable for r in runs)
    t, residual, _ = _step_balance(runs[0].traces, viscous)
    assert np.abs(residual).max() < 1e-3
    assert np.abs(residual[t > 0.5]).max() < 1e-5
    t, residual, speed = _step_balance(runs[1].traces, both)
    sliding = (np.abs(speed) > 0.3) & (t > 0.02)[:, None]
    assert sliding.mean() > 0.6  # most of the run
    assert np.abs(residual[sliding]).max() < 5e-5
    assert np.abs(residual[~sliding]).max() > 0.1  # where the truth formula is not MuJoCo's friction


# --- payload change -----------------------------------------------------------------------------------


def _changed_batch(monkeypatch=None, set_const: bool = True):
    """Three arms, arms 0 and 2 get +0.5 kg through the applier at step 0; a noop mj_setConst if asked."""
    batch = build_batch([ArmVariant()] * 3, timestep_s=H_S, integrator=RK4)
    data = mujoco.MjData(batch.model)
    per_arm = [PayloadChange(mass_kg=0.5, time_s=0.0), None, PayloadChange(mass_kg=0.5, time_s=0.0)]
    applier = PayloadChange.applier(per_arm, batch, data)
    if not set_const:
        monkeypatch.setattr(payload_module, "mj_setConst", lambda model, data: None)
    applier.before_step(0, 0.0)
    return batch


@pytest.fixture(scope="module")
def compiled_heavy():
    """The same three arms compiled with payloads 0.6, 0.1, 0.6 kg."""
    return build_batch([ArmVariant(payload_mass_kg=0.6), ArmVariant(), ArmVariant(payload_mass_kg=0.6)],
                       timestep_s=H_S, integrator=RK4)


STATE_CONSTANTS = ("body_mass", "body_subtreemass", "dof_invweight0", "body_invweight0", "dof_M0",
                   "actuator_acc0", "tendon_invweight0")


@pytest.mark.parametrize("seed", [0, 1])
def test_payload_change_gives_the_inertia_of_the_compiled_heavier_arm(compiled_heavy, seed):
    """After the applier, H, inverse dynamics and MuJoCo's mass-derived constants equal those of a model
    compiled with 0.1 + 0.5 kg, bit for bit; the arm without a change keeps its own; the closed form agrees."""
    batch = _changed_batch()
    rng = np.random.default_rng(seed)
    q, qd, qdd = rng.uniform(-3, 3, (3, 2)), rng.uniform(-3, 3, (3, 2)), rng.uniform(-50, 50, (3, 2))
    changed, compiled = DynamicsModel(batch, slice(None)), DynamicsModel(compiled_heavy, slice(None))
    h = changed.mass_matrix(q).copy()
    np.testing.assert_array_equal(h, compiled.mass_matrix(q))
    np.testing.assert_array_equal(changed.inverse_dynamics(q, qd, qdd), compiled.inverse_dynamics(q, qd, qdd))
    for arm, payload in enumerate((0.6, cf.M_PAYLOAD, 0.6)):
        np.testing.assert_allclose(h[arm], cf.inertia_matrix(q[arm, 1], payload), rtol=1e-9)
    for name in STATE_CONSTANTS:
        np.testing.assert_array_equal(getattr(batch.model, name), getattr(compiled_heavy.model, name), err_msg=name)


def test_payload_change_without_mj_setconst(monkeypatch, compiled_heavy):
    """The answer to "is mj_setConst needed?": not for H to 1e-12 (mj_crb reads body_mass directly; measured
    2.8e-17), but H is then not bit-identical (mj_comPos divides by the stale body_subtreemass, moving the
    reference point of the spatial algebra), and the constants MuJoCo derives from the masses stay stale —
    dof_invweight0 among them, which scales the friction constraint's softness."""
    batch = _changed_batch(monkeypatch, set_const=False)
    rng = np.random.default_rng(0)
    q = rng.uniform(-3, 3, (3, 2))
    h = DynamicsModel(batch, slice(None)).mass_matrix(q).copy()
    h_compiled = DynamicsModel(compiled_heavy, slice(None)).mass_matrix(q)
    np.testing.assert_allclose(h, h_compiled, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(batch.model.body_mass, compiled_heavy.model.body_mass)
    for name in ("body_subtreemass", "dof_invweight0"):
        assert not np.array_equal(getattr(batch.model, name), getattr(compiled_heavy.model, name)), name


def test_payload_applier_acts_once_at_the_nearest_step_and_not_on_frozen_arms():
    batch = build_batch([ArmVariant()] * 3, timestep_s=H_S, integrator=RK4)
    data = mujoco.MjData(batch.model)
    per_arm = [PayloadChange(mass_kg=0.5, time_s=0.3004), PayloadChange(mass_kg=0.2, time_s=0.3004), None]
    applier = PayloadChange.applier(per_arm, batch, data)
    mass = lambda: batch.model.body_mass[batch.payload_body].copy()  # noqa: E731
    for k in range(300):
        applier.before_step(k, k * H_S)
    np.testing.assert_array_equal(mass(), cf.M_PAYLOAD)
    applier.freeze(np.array([False, True, False]))
    applier.before_step(300, 0.3)  # round(0.3004 / 0.001) = 300
    np.testing.assert_allclose(mass(), [cf.M_PAYLOAD + 0.5, cf.M_PAYLOAD, cf.M_PAYLOAD], rtol=1e-15)
    for k in range(301, 400):
        applier.before_step(k, k * H_S)
    np.testing.assert_allclose(mass(), [cf.M_PAYLOAD + 0.5, cf.M_PAYLOAD, cf.M_PAYLOAD], rtol=1e-15)


T_CHANGE = 0.5


@pytest.fixture(scope="module")
def payload_runs():
    """Each controller with and without +0.5 kg at 0.5 s, 1 s runs: {name: (with, without)}."""
    controllers = {"ctc-nominal": CTCGains(model="nominal"), "ctc-plant": CTCGains(model="plant"),
                   "afc-nominal": AFCGains(model="nominal"), "afc-plant": AFCGains(model="plant")}
    scenarios = []
    for gains in controllers.values():
        scenarios += [Scenario(controller=gains, disturbances=(PayloadChange(time_s=T_CHANGE),), simulation=_settings(1.0)),
                      Scenario(controller=gains, simulation=_settings(1.0))]
    results = simulate(scenarios, keep_traces=True)
    return {name: (results[2 * i], results[2 * i + 1]) for i, name in enumerate(controllers)}


@pytest.mark.parametrize("name", ["ctc-nominal", "ctc-plant", "afc-nominal", "afc-plant"])
def test_run_is_unchanged_until_the_payload_change(payload_runs, name):
    """States 0 … k_c are bit-identical to the run without the change; state k_c + 1 is not (measured
    6.0e-7 rad: the change acts within step k_c)."""
    changed, plain = payload_runs[name]
    k_c = round(T_CHANGE / H_S)
    for series in ("q", "qd", "error_m"):
        np.testing.assert_array_equal(getattr(changed.traces, series)[: k_c + 1], getattr(plain.traces, series)[: k_c + 1])
    np.testing.assert_array_equal(changed.traces.current_a[: k_c + 1], plain.traces.current_a[: k_c + 1])
    assert np.abs(changed.traces.q[k_c + 1] - plain.traces.q[k_c + 1]).max() > 1e-8


def test_payload_change_raises_a_nominal_controllers_error(payload_runs):
    """Mean error over (t_c, 1 s] [m], measured: CTC nominal 3.2e-4 vs 1.9e-7 without the change (1700x);
    CTC plant, told of the mass, 4.2e-7; AFC nominal 2.306e-4 vs 2.298e-4 (+0.4 %: AFC measures the
    load instead of modelling it)."""
    k_c = round(T_CHANGE / H_S)

    def after(result):
        return result.traces.error_m[k_c + 1:].mean()

    ctc_changed, ctc_plain = payload_runs["ctc-nominal"]
    assert ctc_changed.stable and after(ctc_changed) > 100 * after(ctc_plain) and after(ctc_changed) > 1e-4
    told, _ = payload_runs["ctc-plant"]
    assert told.stable and after(told) < 1e-5
    afc_changed, afc_plain = payload_runs["afc-nominal"]
    assert afc_changed.stable
    assert after(afc_plain) < after(afc_changed) < 1.05 * after(afc_plain)


def test_afc_told_of_the_heavier_payload_loses_stability(payload_runs):
    """IN = 0.8·diag(H) of the plant grows with the payload, and 0.6 kg lowers the one-step-delay bound on c
    (analysis.c_bound_along_path: 1.19 -> 0.84 at its minimum; the outer loop lowers it further): AFC at
    c = 0.8 with model = plant diverges 30 ms after the change (measured 0.53 s), while the nominal AFC,
    whose IN stays that of 0.1 kg, is stable. The default PayloadChange (+0.5 kg) does this to the default AFC."""
    changed, plain = payload_runs["afc-plant"]
    assert plain.stable
    assert not changed.stable and T_CHANGE < changed.diverged_at_s < T_CHANGE + 0.2
    assert payload_runs["afc-nominal"][0].stable


# --- batches --------------------------------------------------------------------------------------------

MIXED = [
    Scenario(controller=AFCGains(), disturbances=(JointFriction(),), simulation=_settings(1.0)),
    Scenario(controller=AFCGains(), simulation=_settings(1.0)),
    Scenario(controller=PDGains(), disturbances=(PayloadChange(time_s=0.3),), simulation=_settings(1.0)),
    Scenario(controller=CTCGains(model="nominal"),
             disturbances=(PayloadChange(mass_kg=0.2, time_s=0.6), JointFriction(coulomb_nm=0.2)),
             simulation=_settings(1.0)),
    Scenario(controller=TDCGains(), disturbances=(JointFriction(coulomb_nm=1.0, viscous_nm_s_per_rad=0.1),
                                                  ConstantTorque()), simulation=_settings(1.0)),
    Scenario(controller=AFCGains(model="nominal"), disturbances=(PayloadChange(time_s=0.4),), payload_mass_kg=0.3,
             simulation=_settings(1.0)),
    Scenario(controller=DOBGains(), disturbances=(HarmonicForce(), Spring()), simulation=_settings(1.0)),
    Scenario(controller=PIDGains(), disturbances=(JointFriction(), PayloadChange(time_s=0.5)), simulation=_settings(1.0)),
    Scenario(controller=PDGains(kp=50.0, kd=1.0), disturbances=(JointFriction(coulomb_nm=2.0),),  # sticks at times
             simulation=_settings(1.0)),
    Scenario(controller=AFCGains(), disturbances=(PayloadChange(time_s=0.2),), simulation=_settings(1.0)),  # diverges
]


def test_batch_with_friction_and_payload_changes_gives_each_arm_its_solo_result():
    """Bit for bit: metrics, divergence and every trace. (Before the friction applier disabled MuJoCo's
    warm start, the friction arms differed from their solo runs by ~1e-16 rad/s from the first steps: the
    solver chose its warm start by a cost summed over the whole batch.)"""
    batch = simulate(MIXED, keep_traces=True)
    assert sum(not r.stable for r in batch) == 1 and not batch[-1].stable
    assert_solo_results(batch, MIXED)
