"""The MJCF's home keyframe is the path's start, and the AFC stability bound on c is real."""

from __future__ import annotations

import mujoco
import numpy as np
from helpers import controller_for

from afc_mujoco.arms.kinematics import TwoLinkKinematics
from afc_mujoco.arms.model import load_arm_model
from afc_mujoco.arms.path import CirclePath
from afc_mujoco.arms.reference import joint_reference
from afc_mujoco.controllers import AFCGains
from afc_mujoco.disturbances import ConstantTorque
from afc_mujoco.sim.analysis import c_bound_along_path, coupling_eigenvalues
from afc_mujoco.sim.scenario import Scenario, SimulationSettings
from afc_mujoco.sim.simulation import simulate


def test_home_keyframe_is_the_start_of_the_path() -> None:
    model = load_arm_model()
    key = model.key("path_start")
    ref = joint_reference(CirclePath(), TwoLinkKinematics.from_model(model), np.array([0.0]))
    np.testing.assert_allclose(key.qpos, ref.q[0], atol=1e-9)
    np.testing.assert_allclose(key.qvel, ref.qd[0], atol=1e-9)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, key.id)
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(data.site("tip").xpos[:2], [0.25, 0.2], atol=1e-9)


def closed_form_h(t2: float, payload: float = 0.1) -> np.ndarray:
    """Two-link H with the paper's numbers typed in (uniform rods, point masses)."""
    l1, l2, m1, m2, me = 0.25, 0.2236, 0.3, 0.25, 0.8
    s2, j2 = m2 * l2 / 2 + payload * l2, m2 * l2**2 / 3 + payload * l2**2
    h11 = m1 * l1**2 / 3 + me * l1**2 + (m2 + payload) * l1**2 + j2 + 2 * l1 * s2 * np.cos(t2)
    h12 = j2 + l1 * s2 * np.cos(t2)
    return np.array([[h11, h12], [h12, j2]])


def test_coupling_eigenvalues_against_closed_form() -> None:
    for t2 in (0.3, 1.0, 1.66, 2.5):
        h = closed_form_h(t2)
        expected = np.linalg.eigvals(np.diag(np.diag(h)) @ np.linalg.inv(h)).real
        np.testing.assert_allclose(coupling_eigenvalues(h), np.sort(expected), rtol=1e-12)
        # For a 2x2 H the eigenvalues of diag(H)·H⁻¹ are 1/(1 ± ρ), ρ = |h12|/sqrt(h11 h22)
        rho = np.sqrt(h[0, 1] ** 2 / (h[0, 0] * h[1, 1]))
        np.testing.assert_allclose(coupling_eigenvalues(h), [1 / (1 + rho), 1 / (1 - rho)], rtol=1e-12)
    assert np.allclose(coupling_eigenvalues(np.diag([2.0, 3.0])), [1.0, 1.0])


def test_bound_along_path_uses_the_payload() -> None:
    period = np.pi
    t = np.linspace(0.0, period, 720, endpoint=False)
    q = joint_reference(CirclePath(), TwoLinkKinematics(l1=0.25, l2=0.2236), t).q
    for payload in (0.1, 1.0):
        expected = np.array([2 / coupling_eigenvalues(closed_form_h(t2, payload))[-1] for t2 in q[:, 1]])
        np.testing.assert_allclose(c_bound_along_path(CirclePath(), payload_mass_kg=payload), expected, rtol=1e-9)


def test_simulated_afc_respects_the_bound_for_a_heavy_payload() -> None:
    """Payload 1 kg: the bound's minimum is about 0.75. Below it AFC tracks; well above it, it breaks."""
    bound = c_bound_along_path(CirclePath(), payload_mass_kg=1.0).min()
    settings = SimulationSettings(duration_s=4.0)
    low, high = (Scenario(controller=AFCGains(c=c), disturbances=(ConstantTorque(),), payload_mass_kg=1.0,
                          simulation=settings) for c in (0.7 * bound, 1.3 * bound))
    low_result, high_result = simulate([low, high])
    assert low_result.stable and low_result.metrics.mean_error_m < 1e-3
    assert not high_result.stable


def test_linearised_loop_matches_mujoco_near_a_frozen_pose() -> None:
    """Iterating the 6x6 loop map reproduces MuJoCo + AFCController for a small regulation error."""
    from afc_mujoco.arms.model import ArmVariant, build_batch
    from afc_mujoco.controllers import Measurement, ReferenceSample
    from afc_mujoco.controllers.afc import AFCController
    from afc_mujoco.sim.analysis import afc_loop_matrix, spectral_radius
    from afc_mujoco.sim.scenario import INTEGRATORS

    step = 0.001
    batch = build_batch([ArmVariant()], timestep_s=step, integrator=INTEGRATORS["rk4"])
    model, data = batch.model, mujoco.MjData(batch.model)
    pose, offset = np.array([0.3, 1.2]), np.array([2e-5, -1e-5])
    for c, steps in ((0.8, 200), (1.0, 25)):  # stable at this pose, and growing about 1.4x a step
        gains = AFCGains(c=c)
        controller = controller_for(AFCController, [gains], batch)
        h_pose = controller.dynamics.mass_matrix(pose[None])[0].copy()
        reference = ReferenceSample(q=pose, qd=np.zeros(2), qdd=np.zeros(2))
        mujoco.mj_resetData(model, data)
        data.qpos[:] = pose + offset
        loop = afc_loop_matrix(h_pose, gains, step)
        assert (spectral_radius(h_pose, gains, step) > 1.0) == (c > 0.9)
        x = np.concatenate([offset, np.zeros(4)])
        qdd, torque, last_qd = np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(2)
        for _ in range(steps):
            measured = Measurement(data.qpos[None].copy(), data.qvel[None].copy(), qdd, torque)
            data.ctrl[:] = controller.currents(measured, reference)[0]
            mujoco.mj_step(model, data)
            qdd = ((data.qvel - last_qd) / step)[None]
            last_qd = data.qvel.copy()
            torque = data.sensordata[None].copy()
            x = loop @ x
        np.testing.assert_allclose(data.qpos - pose, x[:2], rtol=2e-3, atol=1e-9)
        np.testing.assert_allclose(torque[0], x[4:], rtol=2e-3, atol=1e-9)


def test_critical_c_separates_stable_from_unstable_runs() -> None:
    """The linearised prediction at 1 ms (about 0.95) against full nonlinear runs just below and above it."""
    from afc_mujoco.sim.analysis import critical_c, path_inertia

    c_star = critical_c(path_inertia(CirclePath(), samples=120), AFCGains(), 0.001, tolerance=1e-3)
    assert 0.85 < c_star < 1.05
    settings = SimulationSettings(duration_s=3.2)
    below, above = simulate([Scenario(controller=AFCGains(c=f * c_star), disturbances=(ConstantTorque(),),
                                      simulation=settings) for f in (0.93, 1.1)])
    assert below.stable and below.metrics.mean_error_m < 1e-3
    assert not above.stable


def test_inner_loop_limit_is_the_outer_loop_free_limit_of_critical_c() -> None:
    from afc_mujoco.sim.analysis import critical_c, path_inertia

    inertias = path_inertia(CirclePath(), samples=120)
    # a negligible outer loop: its modes at 1 − O(1e-6) stay clear of the eigenvalue solver's rounding near the
    # double root at 1 (~1e-8: with kp = kd = 1e-9 the radius there exceeded 1 by rounding, by the machine's LAPACK)
    no_outer_loop = AFCGains(kp=1e-3, kd=1e-3)
    assert abs(critical_c(inertias, no_outer_loop, 0.001, tolerance=1e-5)
               - c_bound_along_path(CirclePath(), samples=120).min()) < 1e-4
