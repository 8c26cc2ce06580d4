"""Any MJCF arm: the conventions checked on load, references for any arm, the loop on any arm."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from afc_mujoco.arms.arm import ArmError, load_arm, models_folder
from afc_mujoco.arms.kinematics import ArmKinematics, two_link_of
from afc_mujoco.arms.model import ArmVariant, build_batch
from afc_mujoco.arms.path import CirclePath, JointSinePath
from afc_mujoco.arms.reference import PathError, joint_reference, resolved_reference, two_link_reference
from afc_mujoco.controllers import AFCGains, CTCGains, PDGains
from afc_mujoco.controllers.dynamics import DynamicsModel
from afc_mujoco.disturbances import ConstantTorque, HarmonicForce, Spring
from afc_mujoco.sim.analysis import critical_c, path_inertia
from afc_mujoco.sim.scenario import Scenario, SimulationSettings
from afc_mujoco.sim.simulation import simulate
from afc_mujoco.sim.tracking import SiteTrackError, TrackError

THREE_LINK = (models_folder() / "three_link_arm.xml").read_text()
H_S = 0.001


def _file(tmp_path: Path, text: str, name: str = "arm.xml") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_the_shipped_arms_load_with_their_joint_names():
    assert load_arm("two_link").description.joints == ("shoulder", "elbow")
    assert load_arm("three_link").description.joints == ("shoulder", "elbow", "wrist")
    puma = load_arm("puma560").description
    assert puma.n_joints == 6 and puma.path.axes == (0.0, 1.0, 0.0, 0.0, 0.0, 1.0)  # a vertical plane
    assert load_arm("two_link").description.path == CirclePath()


@pytest.mark.parametrize(("edit", "message"), [
    (lambda s: re.sub(r"<tendon>.*?</tendon>", "", s.replace('<site name="tip" pos="0 0 0"/>', ""), flags=re.S),
     "no site named 'tip'"),
    (lambda s: s.replace('<motor name="elbow" joint="elbow"/>', ""), "joint 'elbow' needs exactly one <motor"),
    (lambda s: s.replace('<jointactuatorfrc name="wrist_torque" joint="wrist"/>', ""),
     "joint 'wrist' needs one <jointactuatorfrc"),
    (lambda s: s.replace('<joint name="wrist"/>', '<joint name="wrist" type="ball"/>'), "slide or hinge"),
    (lambda s: s.replace('<motor name="shoulder" joint="shoulder"/>\n    <motor name="elbow" joint="elbow"/>',
                         '<motor name="elbow" joint="elbow"/>\n    <motor name="shoulder" joint="shoulder"/>'),
     "must be actuator 0 (motors in joint order)"),
    (lambda s: s.replace('<motor name="wrist" joint="wrist"/>', '<motor name="wrist" joint="wrist" gear="-1"/>'),
     "needs gear = Kt > 0"),
    (lambda s: s.replace('<numeric name="afc_path_speed" data="0.2"/>', ""), "afc_path_speed is missing"),
    (lambda s: s.replace('data="1 0 0 0 1 0"', 'data="1 0 0 1 1 0"'), "axes u, v must be orthonormal"),
    (lambda s: s.replace('<numeric name="afc_path_speed" data="0.2"/>', '<numeric name="afc_path_speed" data="1e300"/>'),
     "too large to represent"),  # ω = v / r and r ω² overflow: an error, not NaN references and a RuntimeWarning
    (lambda s: s.replace('<site name="tip" pos="0 0 0"/>', '<site name="tip" pos="0.01 0 0"/>'),
     "centre of mass is 0.01 m from site 'tip'"),
    (lambda s: s.replace("<mujoco", "<mujoc", 1), "MuJoCo cannot load it"),
])
def test_a_file_breaking_a_convention_is_a_one_line_error_naming_it(tmp_path, edit, message):
    file = _file(tmp_path, edit(THREE_LINK))
    with pytest.raises(ArmError) as error:
        load_arm(file)
    assert message in str(error.value) and file in str(error.value) and "\n" not in str(error.value)


def test_an_unknown_name_or_a_missing_file_is_an_error(tmp_path):
    with pytest.raises(ArmError, match="unknown arm 'ur5'"):
        load_arm("ur5")
    with pytest.raises(ArmError, match="does not exist"):
        load_arm(str(tmp_path / "missing.xml"))


def test_bench_with_a_broken_arm_file_is_one_line_and_exit_2(run_cli, tmp_path):
    file = _file(tmp_path, THREE_LINK.replace('<motor name="wrist" joint="wrist"/>', ""))
    code, _, err = run_cli("bench", "--arm", file, "--no-record", "--out", str(tmp_path / "out"))
    assert code == 2 and len(err.strip().splitlines()) == 1 and "joint 'wrist' needs exactly one <motor" in err
    assert not (tmp_path / "out" / "results.json").exists()


def test_a_users_arm_that_follows_the_conventions_runs_without_code(run_cli, tmp_path):
    """The three-link file with its own joint names, a spring-less file (the batch adds the spring)
    and its circle moved: run names the arm and its file's hash in results.json."""
    text = THREE_LINK
    for old, new in (("shoulder", "j1"), ("elbow", "j2"), ("wrist", "j3")):
        text = re.sub(rf'(name|joint)="{old}', rf'\1="{new}', text)
    text = re.sub(r"<tendon>.*?</tendon>", "", text, flags=re.S).replace(
        '<site name="spring_anchor" pos="0.25 0.1 0" rgba="0.2 0.6 0.9 1"/>', "")
    text = text.replace('<numeric name="afc_path_centre" data="0.25 0.1 0"/>',
                        '<numeric name="afc_path_centre" data="0.2 0.15 0"/>')
    file = _file(tmp_path, text, "my_arm.xml")
    assert load_arm(file).description.joints == ("j1", "j2", "j3")
    code, _, err = run_cli("run", "--arm", file, "--controller", "afc", "-p", "afc.c=0.25", "--disturbance", "spring",
                           "--duration", "1", "--no-record", "--out", str(tmp_path / "out"))
    assert code == 0, err
    (case,) = json.loads((tmp_path / "out" / "results.json").read_text())["cases"]
    assert case["parameters"]["arm"]["name"] == "my_arm" and case["parameters"]["arm"]["file"] == "my_arm.xml"
    assert case["parameters"]["arm"]["sha256"] == load_arm(file).sha256
    assert case["parameters"]["disturbances"]["spring"]["anchor_m"] == [0.2, 0.15, 0.0]  # the circle's centre
    assert case["stable"] and case["mean_error_m"] < 2e-3


def test_the_general_reference_gives_the_two_link_closed_form():
    """The closed form is the paper arm's fast path: the integrated resolved-acceleration IK gives the
    same reference (to its RK4 error) on that arm."""
    arm = load_arm("two_link")
    t = np.arange(2001) * H_S
    closed = two_link_of(arm.load_model())
    assert closed is not None
    fast = two_link_reference(CirclePath(), closed, t)
    general = resolved_reference(CirclePath(), ArmKinematics(arm.load_model()), np.asarray(arm.description.home), t)
    np.testing.assert_allclose(general.q, fast.q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(general.qd, fast.qd, rtol=0, atol=2e-8)
    np.testing.assert_allclose(general.qdd, fast.qdd, rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", ["three_link", "puma560"])
def test_the_reference_follows_the_circle_and_its_derivatives_are_consistent(name):
    """End point on the path to 1e-9 m; central differences of q and q̇ give q̇ and q̈ to O(h^2)."""
    arm = load_arm(name)
    reference = joint_reference(arm.description.path, arm, np.arange(3001) * H_S)
    kinematics = ArmKinematics(arm.load_model())
    np.testing.assert_allclose(kinematics.end_point(reference.q[::50]), reference.end_point[::50], rtol=0, atol=1e-9)
    qd_fd = (reference.q[2:] - reference.q[:-2]) / (2 * H_S)
    qdd_fd = (reference.qd[2:] - reference.qd[:-2]) / (2 * H_S)
    np.testing.assert_allclose(qd_fd, reference.qd[1:-1], rtol=0, atol=1e-5)
    np.testing.assert_allclose(qdd_fd, reference.qdd[1:-1], rtol=0, atol=1e-4)
    # a redundant arm is held near its home posture by the null-space term: no drift along the self-motion
    assert np.abs(reference.q[-1] - reference.q[0]).max() < 0.5


def test_a_path_out_of_reach_is_an_error_before_any_step():
    arm = load_arm("three_link")
    with pytest.raises(PathError, match="out of the arm's reach"):
        Scenario(arm=arm, path=CirclePath(centre_m=(0.6, 0.0, 0.0)))
    with pytest.raises(PathError, match="leaves the arm's reachable workspace"):
        Scenario(arm=arm, path=CirclePath(centre_m=(0.35, 0.0, 0.0), radius_m=0.2))
    with pytest.raises(PathError, match="reachable workspace"):
        Scenario(path=CirclePath(centre_m=(0.25, 0.1, 0.0), radius_m=0.4))  # the two-link closed form


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_a_path_whose_rates_overflow_is_an_error_not_a_warning():
    with pytest.raises(ValueError, match="too large to represent"):
        CirclePath(speed_m_s=1e300, radius_m=1e-10)
    with pytest.raises(ValueError, match="too large to represent"):
        CirclePath(speed_m_s=0.9, radius_m=5e-309)  # ω overflows though r ω² = v² / r would not
    with pytest.raises(ValueError, match="too large to represent"):
        JointSinePath(centre=(0.0,), amplitude=(1e300,), frequency_rad_s=1e10)
    CirclePath(speed_m_s=1e3, radius_m=1e-3).end_point(np.linspace(0.0, 10.0, 11))  # large, not overflowing


def test_a_joint_outside_its_range_is_an_error():
    arm = load_arm("puma560")
    with pytest.raises(PathError, match="outside its range"):
        Scenario(arm=arm, path=JointSinePath(centre=(0.0,) * 6, amplitude=(3.0, 0, 0, 0, 0, 0)))


def test_the_site_track_error_equals_the_closed_form_one():
    arm = load_arm("two_link")
    batch = build_batch([ArmVariant()] * 5, timestep_s=H_S, integrator=mujoco.mjtIntegrator.mjINT_RK4, arm=arm)
    data = mujoco.MjData(batch.model)
    q = np.random.default_rng(3).uniform(-3, 3, (5, 2))
    batch.reshape(data.qpos)[:] = q
    desired = np.array([0.3, 0.1, 0.0])
    site = SiteTrackError(batch.model, data, batch.tip_site)(q, desired, np.empty(5))
    closed = two_link_of(arm.load_model())
    assert closed is not None
    fast = TrackError(closed, 5)(q, desired[:2, None], np.empty(5))
    np.testing.assert_allclose(site, fast, rtol=1e-13, atol=1e-16)


def test_disturbances_fit_the_arm():
    arm = load_arm("puma560")
    scenario = Scenario(arm=arm, disturbances=(ConstantTorque(), Spring(), HarmonicForce()))
    torque, spring, harmonic = scenario.disturbances
    assert torque.torque_nm == (10.0,) * 6
    assert spring.anchor_m == arm.description.path.centre_m
    assert harmonic.direction == (0.0, 1.0, 0.0)  # the circle's u axis


def test_the_puma_under_gravity_ctc_holds_the_path_and_pd_sags():
    """Gravity acts on the vertical arm: CTC models it, PD (the paper's gains) does not."""
    arm = load_arm("puma560")
    settings = SimulationSettings(duration_s=1.0)
    ctc, pd = simulate([Scenario(arm=arm, controller=CTCGains(), simulation=settings),
                        Scenario(arm=arm, controller=PDGains(), simulation=settings)])
    assert ctc.stable and ctc.metrics is not None and ctc.metrics.max_error_m < 2e-3
    assert not pd.stable  # lost: more than 5 cm off the path


def test_afc_is_stable_below_the_linearised_critical_c_and_unstable_above_on_the_three_link_arm():
    arm = load_arm("three_link")
    c_star = critical_c(path_inertia(arm=arm, samples=48), AFCGains(), H_S, tolerance=1e-3)
    settings = SimulationSettings(duration_s=2.0)
    below, above = simulate([Scenario(arm=arm, controller=AFCGains(c=c_star - 0.05), simulation=settings),
                             Scenario(arm=arm, controller=AFCGains(c=c_star + 0.05), simulation=settings)])
    assert 0.2 < c_star < 0.5 and below.stable and not above.stable


def test_the_controllers_dynamics_are_the_arms():
    """DynamicsModel's H on the PUMA equals mj_fullM of the arm's own file."""
    arm = load_arm("puma560")
    batch = build_batch([ArmVariant()] * 2, timestep_s=H_S, integrator=mujoco.mjtIntegrator.mjINT_RK4, arm=arm)
    q = np.random.default_rng(1).uniform(-1, 1, (2, 6))
    h = DynamicsModel(batch, slice(None)).mass_matrix(q)
    model = arm.load_model()
    data = mujoco.MjData(model)
    for row in range(2):
        data.qpos[:] = q[row]
        mujoco.mj_forward(model, data)
        full = np.zeros((6, 6))
        mujoco.mj_fullM(model, data, full)
        np.testing.assert_allclose(h[row], full, rtol=1e-12, atol=1e-14)


def test_the_controllers_inverse_dynamics_equal_mj_inverse_on_an_arm_with_armature():
    """The PUMA's rotor inertias (armature) are part of H and of the inverse dynamics a CTC applies."""
    arm = load_arm("puma560")
    batch = build_batch([ArmVariant()], timestep_s=H_S, integrator=mujoco.mjtIntegrator.mjINT_RK4, arm=arm)
    rng = np.random.default_rng(2)
    q, qd, qdd = rng.uniform(-1, 1, (3, 1, 6))
    tau = DynamicsModel(batch, slice(None)).inverse_dynamics(q, qd, qdd)
    model = arm.load_model()
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:], data.qacc[:] = q[0], qd[0], qdd[0]
    mujoco.mj_inverse(model, data)
    assert model.dof_armature.min() > 0.1
    np.testing.assert_allclose(tau[0], data.qfrc_inverse, rtol=1e-12, atol=1e-10)


def test_the_end_point_wrench_is_what_mujoco_applies_and_what_virtual_work_gives():
    """Td of the wrench (Jpᵀ F + Jrᵀ M) equals the generalised force MuJoCo makes of xfrc_applied,
    and the virtual work of F and M over finite-differenced tip motion."""
    from afc_mujoco.disturbances import DisturbanceSet, TipWrench

    arm = load_arm("puma560")
    (wrench,) = Scenario(arm=arm, disturbances=(TipWrench(force_n=(3.0, -2.0, -10.0), torque_nm=(0.5, 1.0, -0.7)),)
                         ).disturbances
    batch = build_batch([ArmVariant()], timestep_s=H_S, integrator=mujoco.mjtIntegrator.mjINT_RK4, arm=arm)
    data = mujoco.MjData(batch.model)
    q = np.array([0.3, -0.4, 0.6, 0.2, 0.8, -0.5])
    data.qpos[:] = q
    DisturbanceSet([(wrench,)], batch, data).start()
    mujoco.mj_forward(batch.model, data)
    applied = data.qfrc_smooth + data.qfrc_bias - data.qfrc_passive - data.qfrc_actuator - data.qfrc_applied
    kinematics = ArmKinematics(arm.load_model())
    td = wrench.joint_torque(kinematics, q[None], q[None] * 0, np.zeros(1))[0]
    np.testing.assert_allclose(td, applied, rtol=1e-12, atol=1e-12)
    model = arm.load_model()
    scratch = mujoco.MjData(model)
    tip = model.site("tip").id
    step, virtual = 1e-6, np.zeros(6)
    for j in range(6):
        poses = []
        for sign in (1, -1):
            scratch.qpos[:] = q
            scratch.qpos[j] += sign * step
            mujoco.mj_kinematics(model, scratch)
            poses.append((scratch.site_xpos[tip].copy(), scratch.site_xmat[tip].reshape(3, 3).copy()))
        (p1, r1), (p2, r2) = poses
        spin = r1 @ r2.T  # ≈ I + [δθ]× for the small rotation from pose 2 to pose 1
        angle = 0.5 * np.array([spin[2, 1] - spin[1, 2], spin[0, 2] - spin[2, 0], spin[1, 0] - spin[0, 1]])
        virtual[j] = ((p1 - p2) @ np.array(wrench.force_n) + angle @ np.array(wrench.torque_nm)) / (2 * step)
    np.testing.assert_allclose(td, virtual, rtol=0, atol=1e-7)


def test_a_sweep_over_arms_from_a_toml_file(run_cli, tmp_path):
    """`arm` is a sweep parameter and TOML key: each arm's scenarios batch apart, each names its arm."""
    spec = tmp_path / "arms.toml"
    spec.write_text('[grid]\narm = ["two_link", "puma560"]\ncontroller = ["ctc"]\nduration_s = 0.5\n')
    code, _, err = run_cli("sweep", str(spec), "--no-figures", "--workers", "1", "--out", str(tmp_path / "out"))
    assert code == 0, err
    rows = json.loads((tmp_path / "out" / "results.json").read_text())["scenarios"]
    assert [r["parameters"]["arm"]["name"] for r in rows] == ["two_link", "puma560"]
    assert all(r["stable"] for r in rows)


def test_critical_c_prints_the_arms_linearised_limit(run_cli):
    code, out, err = run_cli("critical-c", "--arm", "three_link", "--samples", "48")
    assert code == 0, err
    assert "three_link" in out and "stable for c < 0.32" in out


def test_a_two_link_arm_with_a_joint_range_the_path_leaves_is_refused(tmp_path):
    text = (models_folder() / "two_link_arm.xml").read_text().replace('<joint name="elbow"/>',
                                                                     '<joint name="elbow" range="-0.5 0.5"/>')
    with pytest.raises(PathError, match="joint 'elbow' to 1.66, outside its range"):
        Scenario(arm=load_arm(_file(tmp_path, text)))


def test_the_copies_of_an_arm_with_collidable_geoms_never_touch(tmp_path):
    """A user's file may leave contacts on (MuJoCo's default): the batch switches them off, so the same
    scenario gives the same numbers alone and beside other arms."""
    text = THREE_LINK.replace('contype="0" conaffinity="0" ', "").replace('<flag contact="disable"/>', "")
    arm = load_arm(_file(tmp_path, text))
    settings = SimulationSettings(duration_s=0.5)
    alone = simulate([Scenario(arm=arm, controller=CTCGains(), simulation=settings)])[0]
    together = simulate([Scenario(arm=arm, controller=CTCGains(), simulation=settings),
                         Scenario(arm=arm, controller=AFCGains(c=0.25), simulation=settings)])[0]
    assert alone.metrics == together.metrics and alone.stable


def test_the_shipped_arms_are_found_in_an_installed_layout(tmp_path, monkeypatch):
    """A wheel puts the MJCF files in afc_mujoco/models: the folder beside the package is used first."""
    import afc_mujoco.arms.arm as arm_module

    package = tmp_path / "site" / "afc_mujoco"
    (package / "arms").mkdir(parents=True)
    (package / "models").mkdir()
    (package / "models" / "two_link_arm.xml").write_text("<mujoco/>")
    monkeypatch.setattr(arm_module, "__file__", str(package / "arms" / "arm.py"))
    assert arm_module.models_folder() == package / "models"


def test_the_portable_functions_agree_with_numpys():
    """portable.solve_2x2 solves (either pivot row) to rounding; arccos, arctan2 are the C library's."""
    from afc_mujoco.arms import portable

    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(1000, 2, 2)), rng.normal(size=(1000, 2))
    a[:500, 0, 0] *= 1e-3  # the second row is the pivot
    x = portable.solve_2x2(a, b)
    np.testing.assert_allclose((a @ x[..., None])[..., 0], b, rtol=0, atol=1e-9)
    np.testing.assert_allclose(x, np.linalg.solve(a, b[..., None])[..., 0], rtol=1e-9, atol=1e-12)
    y, z = rng.normal(size=(2, 64))
    assert portable.arctan2(y, z).tolist() == [math.atan2(p, q) for p, q in zip(y, z)]
    cosines = np.tanh(y)
    assert portable.arccos(cosines).tolist() == [math.acos(c) for c in cosines]
