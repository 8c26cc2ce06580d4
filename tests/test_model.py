"""The compiled MJCF against the paper's table and the closed-form two-link dynamics.

The oracle (tests/closed_form.py) is typed in from the paper's numbers; nothing here reads the
expected values from the package.
"""

from __future__ import annotations

import closed_form as cf
import mujoco
import numpy as np
import pytest

from afc_mujoco.arms.model import ArmVariant, build_batch, load_arm_model
from afc_mujoco.controllers.dynamics import DynamicsModel

RK4 = mujoco.mjtIntegrator.mjINT_RK4
ELBOW_ANGLES = [0.0, 0.3, 1.0, np.pi / 2, 2.2, 3.0, -0.7]
POSES = [(0.0, 0.0), (0.4, 1.1), (-1.3, 2.5), (2.9, -0.6), (1.0, np.pi)]


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return load_arm_model()


def _full_inertia(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    return full


def _inertia_about_world_z(model: mujoco.MjModel, body: str) -> float:
    """Izz of a body about its centre of mass, from the principal inertia and its frame."""
    b = model.body(body)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, b.iquat)
    rot = rot.reshape(3, 3)  # columns: principal axes in the body frame (body frame = world at q=0)
    return float(np.sum(rot[2, :] ** 2 * b.inertia))


# --- the paper's table, read by name --------------------------------------------------------------


def test_link_lengths_from_body_positions(model):
    np.testing.assert_allclose(model.body("upper_arm").pos, [0, 0, 0], atol=0)
    np.testing.assert_allclose(model.body("forearm").pos, [cf.L1, 0, 0], rtol=1e-12, atol=0)
    np.testing.assert_allclose(model.body("elbow_motor").pos, [cf.L1, 0, 0], rtol=1e-12, atol=0)
    np.testing.assert_allclose(model.body("shoulder_motor").pos, [0, 0, 0], atol=0)
    np.testing.assert_allclose(model.body("payload").pos, [cf.L2, 0, 0], rtol=1e-12, atol=0)
    # the end-point site sits on the payload's centre of mass
    np.testing.assert_allclose(model.site("tip").pos, [0, 0, 0], atol=0)
    assert model.site("tip").bodyid[0] == model.body("payload").id


@pytest.mark.parametrize(
    ("body", "mass"),
    [
        ("upper_arm", cf.M1),
        ("shoulder_motor", cf.M_SHOULDER_MOTOR),
        ("elbow_motor", cf.M_ELBOW_MOTOR),
        ("forearm", cf.M2),
        ("payload", cf.M_PAYLOAD),
    ],
)
def test_body_masses(model, body, mass):
    assert model.body(body).mass[0] == pytest.approx(mass, rel=1e-12)


def test_total_mass(model):
    total = cf.M1 + cf.M2 + cf.M_SHOULDER_MOTOR + cf.M_ELBOW_MOTOR + cf.M_PAYLOAD
    assert model.body("upper_arm").subtreemass[0] == pytest.approx(total, rel=1e-12)


def test_centres_of_mass(model):
    np.testing.assert_allclose(model.body("upper_arm").ipos, [cf.LC1, 0, 0], rtol=1e-12, atol=0)
    np.testing.assert_allclose(model.body("forearm").ipos, [cf.LC2, 0, 0], rtol=1e-12, atol=0)
    for point_mass in ("shoulder_motor", "elbow_motor", "payload"):
        np.testing.assert_allclose(model.body(point_mass).ipos, [0, 0, 0], atol=0)


def test_rod_inertias_about_z(model):
    assert _inertia_about_world_z(model, "upper_arm") == pytest.approx(cf.I1, rel=1e-9)
    assert _inertia_about_world_z(model, "forearm") == pytest.approx(cf.I2, rel=1e-9)


def test_point_masses_have_no_rotational_inertia(model):
    for point_mass in ("shoulder_motor", "elbow_motor", "payload"):
        np.testing.assert_array_equal(model.body(point_mass).inertia, [0, 0, 0])


def test_motors_gear_is_torque_constant(model):
    for joint in ("shoulder", "elbow"):
        act = model.actuator(joint)
        assert act.trntype[0] == mujoco.mjtTrn.mjTRN_JOINT
        assert act.trnid[0] == model.joint(joint).id
        np.testing.assert_allclose(act.gear, [cf.KT, 0, 0, 0, 0, 0], rtol=1e-12, atol=0)


def test_joint_torque_is_kt_times_current(model):
    data = mujoco.MjData(model)
    data.ctrl[:] = [1.7, -0.4]  # [A]
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.qfrc_actuator, cf.KT * np.array([1.7, -0.4]), rtol=1e-12)
    np.testing.assert_allclose(data.sensordata, cf.KT * np.array([1.7, -0.4]), rtol=1e-12)


def test_joints_are_ideal_z_hinges(model):
    assert model.njnt == 2 and model.nv == 2
    for joint in ("shoulder", "elbow"):
        j = model.joint(joint)
        assert j.type[0] == mujoco.mjtJoint.mjJNT_HINGE
        np.testing.assert_array_equal(j.axis, [0, 0, 1])
        assert j.stiffness[0] == 0
        assert j.limited[0] == 0
    np.testing.assert_array_equal(model.dof_damping, 0)
    np.testing.assert_array_equal(model.dof_frictionloss, 0)
    np.testing.assert_array_equal(model.dof_armature, 0)
    # without a spring disturbance the tendon exerts nothing
    np.testing.assert_array_equal(model.tendon_stiffness, 0)
    np.testing.assert_array_equal(model.tendon_damping, 0)


@pytest.mark.parametrize("pose", POSES)
def test_gravity_produces_no_joint_torque(model, pose):
    assert np.linalg.norm(model.opt.gravity) > 0  # gravity is on, along -z
    data = mujoco.MjData(model)
    data.qpos[:] = pose
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.qfrc_bias, 0, atol=1e-14)
    np.testing.assert_allclose(data.qfrc_passive, 0, atol=1e-14)
    np.testing.assert_allclose(data.qacc, 0, atol=1e-12)


# --- dynamics against the closed form -----------------------------------------------------------


@pytest.mark.parametrize("q2", ELBOW_ANGLES)
def test_mass_matrix_equals_closed_form(model, q2):
    data = mujoco.MjData(model)
    for q1 in (0.0, 1.9, -2.4):  # H does not depend on the shoulder angle
        data.qpos[:] = [q1, q2]
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(_full_inertia(model, data), cf.inertia_matrix(q2), rtol=1e-9, atol=0)


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("velocity", [(1.2, -0.7), (0.0, 2.0), (-3.0, 0.0), (2.5, 1.5)])
def test_bias_force_equals_closed_form_coriolis(model, pose, velocity):
    data = mujoco.MjData(model)
    data.qpos[:] = pose
    data.qvel[:] = velocity
    mujoco.mj_forward(model, data)
    expected = cf.coriolis(np.array(pose), np.array(velocity))
    np.testing.assert_allclose(data.qfrc_bias, expected, rtol=1e-9, atol=1e-14)


def test_free_acceleration_equals_closed_form(model):
    """H q'' + c = Kt I: MuJoCo's forward dynamics against the closed form solved for q''."""
    data = mujoco.MjData(model)
    q, qd, current = np.array([0.6, 1.4]), np.array([1.1, -2.0]), np.array([0.9, -0.5])
    data.qpos[:], data.qvel[:], data.ctrl[:] = q, qd, current
    mujoco.mj_forward(model, data)
    expected = np.linalg.solve(cf.inertia_matrix(q[1]), cf.KT * current - cf.coriolis(q, qd))
    np.testing.assert_allclose(data.qacc, expected, rtol=1e-9)


def test_stepping_produces_no_warnings(model):
    model = load_arm_model()
    model.tendon_stiffness[0] = 250.0
    data = mujoco.MjData(model)
    data.qpos[:] = [0.3, 1.2]
    data.qvel[:] = [1.0, -1.0]
    payload = model.body("payload").id
    for k in range(2000):
        t = k * model.opt.timestep
        data.ctrl[:] = [0.5 * np.sin(3 * t), -0.4 * np.cos(2 * t)]
        data.qfrc_applied[:] = [0.1, -0.1]
        data.xfrc_applied[payload, :3] = [2.0 * np.sin(5 * t), 0.0, 0.0]
        mujoco.mj_step(model, data)
    assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()
    assert [w.number for w in data.warning] == [0] * len(data.warning)


# --- batches ------------------------------------------------------------------------------------

PAYLOADS = [0.0, 0.1, 0.5, 2.0]


@pytest.fixture(scope="module")
def payload_batch():
    return build_batch(
        [ArmVariant(payload_mass_kg=m) for m in PAYLOADS], timestep_s=0.001, integrator=RK4
    )


def test_batch_reads_variant_payloads(payload_batch):
    m = payload_batch.model
    for i, mass in enumerate(PAYLOADS):
        assert m.body(f"arm{i}/payload").mass[0] == pytest.approx(mass, rel=1e-12)
        assert m.body(f"arm{i}/forearm").mass[0] == pytest.approx(cf.M2, rel=1e-12)
    np.testing.assert_allclose(payload_batch.motor_gear, cf.KT, rtol=1e-12)
    assert m.opt.timestep == 0.001 and m.opt.integrator == RK4


def test_batch_mass_matrix_per_arm_equals_closed_form(payload_batch):
    q = np.array([[0.1, 0.4], [-0.8, 1.7], [2.0, 2.9], [0.5, -1.1]])  # (N, 2)
    hm = DynamicsModel(payload_batch, slice(None)).mass_matrix(q)
    for i, mass in enumerate(PAYLOADS):
        np.testing.assert_allclose(hm[i], cf.inertia_matrix(q[i, 1], mass), rtol=1e-9, atol=0)


def test_batch_mass_matrix_payload_dependence(payload_batch):
    """H(payload) - H(payload 0) at the same pose: isolates how the payload enters H."""
    q = np.tile([0.7, 1.3], (len(PAYLOADS), 1))
    hm = DynamicsModel(payload_batch, slice(None)).mass_matrix(q)
    for i, mass in enumerate(PAYLOADS):
        expected = cf.inertia_matrix(1.3, mass) - cf.inertia_matrix(1.3, 0.0)
        np.testing.assert_allclose(hm[i] - hm[0], expected, rtol=1e-9, atol=1e-15)


def test_batch_diagonal_of_a_subset_of_arms(payload_batch):
    arms = np.array([1, 2])
    q = np.array([[0.2, 2.1], [1.0, 0.5]])
    diag = DynamicsModel(payload_batch, slice(1, 3)).inertia_diagonal(q)
    for row, arm in enumerate(arms):
        expected = np.diagonal(cf.inertia_matrix(q[row, 1], PAYLOADS[arm]))
        np.testing.assert_allclose(diag[row], expected, rtol=1e-9, atol=0)


def test_batch_arms_are_independent(payload_batch):
    m = payload_batch.model
    data = mujoco.MjData(m)
    data.qpos[:] = [0.1, 0.4, -0.8, 1.7, 2.0, 2.9, 0.5, -1.1]
    data.qvel[:] = [0.3, -0.2, 1.0, 0.5, -0.4, 0.9, 0.0, 1.2]
    mujoco.mj_forward(m, data)
    before = _full_inertia(m, data)
    bias_before = data.qfrc_bias.copy()
    n = payload_batch.n_arms
    blocks = before.reshape(n, 2, n, 2)
    for i in range(n):
        for j in range(n):
            if i != j:
                np.testing.assert_array_equal(blocks[i, :, j, :], 0)
    data.qpos[2:4] = [1.5, 0.2]  # move arm 1 only
    data.qvel[2:4] = [-2.0, 3.0]
    mujoco.mj_forward(m, data)
    after = _full_inertia(m, data).reshape(n, 2, n, 2)
    for i in (0, 2, 3):
        np.testing.assert_array_equal(after[i, :, i, :], blocks[i, :, i, :])
        np.testing.assert_array_equal(data.qfrc_bias[2 * i : 2 * i + 2], bias_before[2 * i : 2 * i + 2])
    assert not np.array_equal(after[1, :, 1, :], blocks[1, :, 1, :])


def test_controller_diagonal_is_exactly_mj_fullM_diagonal(payload_batch):
    """The per-step diag(H) read from MuJoCo's sparse d.M equals the diagonal mj_fullM gives, bit for bit."""
    dynamics = DynamicsModel(payload_batch, slice(None))
    model, n = payload_batch.model, payload_batch.n_arms
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = rng.uniform(-3.0, 3.0, size=(n, 2))
        diag = dynamics.inertia_diagonal(q).copy()
        blocks = dynamics.mass_matrix(q).copy()
        dense = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, dynamics.data, dense)
        full = dense.reshape(n, 2, n, 2)[np.arange(n), :, np.arange(n), :]
        np.testing.assert_array_equal(diag, np.diagonal(full, axis1=1, axis2=2))
        np.testing.assert_array_equal(blocks, full)
