"""The simulation loop: determinism, batch independence, what the controller sees, conservation,
and AFC's disturbance estimate against the closed-form equations of motion."""

from __future__ import annotations

import dataclasses

import closed_form as cf
import mujoco
import numpy as np
import pytest

from afc_mujoco.arms.model import load_arm_model
from afc_mujoco.controllers import CONTROLLERS, AFCGains, Measurement, PDGains
from afc_mujoco.disturbances import ConstantTorque, Disturbance, DisturbanceSet, HarmonicForce, Spring
from afc_mujoco.sim.scenario import Scenario, SimulationSettings
from afc_mujoco.sim.simulation import BatchRun, simulate

H_S = 0.001
ALL = (ConstantTorque(), Spring(), HarmonicForce())


def _settings(duration_s: float) -> SimulationSettings:
    return SimulationSettings(timestep_s=H_S, integrator="rk4", duration_s=duration_s)


def _trace_arrays(traces) -> dict[str, np.ndarray | None]:
    return {f.name: getattr(traces, f.name) for f in dataclasses.fields(traces)}


def _assert_same_result(a, b, *, atol: float) -> None:
    assert a.stable == b.stable
    assert a.diverged_at_s == b.diverged_at_s
    for field in ("mean_error_m", "rms_error_m", "max_error_m"):
        x, y = getattr(a.metrics, field), getattr(b.metrics, field)
        assert x == pytest.approx(y, rel=atol, abs=0), field
    ta, tb = _trace_arrays(a.traces), _trace_arrays(b.traces)
    for name, value in ta.items():
        if value is None:
            assert tb[name] is None, name
        else:
            np.testing.assert_allclose(value, tb[name], rtol=0, atol=atol, err_msg=name)


# --- determinism and batches --------------------------------------------------------------------


def test_same_scenario_twice_gives_identical_results():
    scenario = Scenario(controller=AFCGains(), disturbances=ALL, simulation=_settings(1.0))
    first, second = simulate([scenario], keep_traces=True)[0], simulate([scenario], keep_traces=True)[0]
    assert first.metrics == second.metrics
    for name, value in _trace_arrays(first.traces).items():
        np.testing.assert_array_equal(value, _trace_arrays(second.traces)[name], err_msg=name)


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_mujocos_profiling_timers_are_off_while_a_batch_runs_and_on_again_after(engine):
    """The bindings' clock behind `d.timer` (nearly half of a one-arm step) is not read during a run, and the
    process gets it back: mj_step times itself again afterwards. The numbers are the same either way (the
    golden file)."""
    if engine == "compiled":
        pytest.importorskip("numba")
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><joint/><geom size='.1'/></body>"
                                           "</worldbody></mujoco>")
    timed = mujoco.MjData(model)
    mujoco.mj_step(model, timed)
    assert timed.timer[mujoco.mjtTimer.mjTIMER_STEP].duration > 0  # the clock is on before
    run = BatchRun([Scenario(controller=AFCGains(), simulation=_settings(0.05))], engine=engine)
    run.run()
    assert run.engine_used == engine
    assert run.data.time == pytest.approx(0.05)  # stepped, and timed by nobody
    assert run.data.timer[mujoco.mjtTimer.mjTIMER_STEP].duration == 0.0
    again = mujoco.MjData(model)
    mujoco.mj_step(model, again)
    assert again.timer[mujoco.mjtTimer.mjTIMER_STEP].duration > 0


def test_overlapping_runs_in_threads_give_mujocos_clock_back_once_the_last_ends():
    """timers_off blocks that overlap (two batches in two threads, as a threaded Dask worker may run them)
    in any order of leaving: the clock is off while any runs, and the one the process had comes back."""
    from afc_mujoco.kernel.mujoco_c import _TIME_CALLBACK, timers_off

    clock = _TIME_CALLBACK.value
    assert clock is not None  # the bindings' clock
    first, second = timers_off(), timers_off()
    first.__enter__()
    second.__enter__()
    first.__exit__(None, None, None)  # the first to enter leaves first
    assert _TIME_CALLBACK.value is None
    second.__exit__(None, None, None)
    assert _TIME_CALLBACK.value == clock


def test_keep_traces_does_not_change_metrics():
    scenario = Scenario(controller=AFCGains(), disturbances=ALL, simulation=_settings(0.5))
    assert simulate([scenario])[0].metrics == simulate([scenario], keep_traces=True)[0].metrics


BATCH_DURATION_S = 1.5
GOOD_AFC = Scenario(controller=AFCGains(c=0.8), disturbances=(ConstantTorque(), Spring()),
                    simulation=_settings(BATCH_DURATION_S))
BAD_AFC = Scenario(controller=AFCGains(c=1.5), disturbances=(ConstantTorque(), Spring(anchor_m=(0.3, 0.0))),
                   simulation=_settings(BATCH_DURATION_S))
# diverges later (~0.43 s), after chattering alongside the others; its harmonic force is frozen too
LATE_AFC = Scenario(controller=AFCGains(c=1.05), disturbances=(HarmonicForce(),), simulation=_settings(BATCH_DURATION_S))
PD = Scenario(controller=PDGains(), disturbances=(Spring(stiffness_n_per_m=100.0), HarmonicForce()),
              simulation=_settings(BATCH_DURATION_S))


@pytest.fixture(scope="module")
def solo():
    scenarios = (("good", GOOD_AFC), ("bad", BAD_AFC), ("late", LATE_AFC), ("pd", PD))
    return {name: simulate([s], keep_traces=True)[0] for name, s in scenarios}


@pytest.mark.parametrize("order", [("good", "bad", "pd", "late"), ("pd", "late", "bad", "good")])
def test_batch_gives_each_scenario_its_solo_result(solo, order):
    scenarios = {"good": GOOD_AFC, "bad": BAD_AFC, "late": LATE_AFC, "pd": PD}
    batch = simulate([scenarios[name] for name in order], keep_traces=True)
    by_name = dict(zip(order, batch, strict=True))
    for name in order:
        assert by_name[name].scenario is scenarios[name]
    assert solo["good"].stable and solo["pd"].stable
    _assert_same_result(by_name["good"], solo["good"], atol=1e-12)
    _assert_same_result(by_name["pd"], solo["pd"], atol=1e-12)
    for name in ("bad", "late"):
        bad = by_name[name]
        assert bad.stable is False and bad.metrics is None
        assert bad.diverged_at_s == solo[name].diverged_at_s
        assert 0.0 < bad.diverged_at_s < BATCH_DURATION_S
        k = int(round(bad.diverged_at_s / H_S))
        np.testing.assert_allclose(bad.traces.q[: k + 1], solo[name].traces.q[: k + 1], rtol=0, atol=1e-12)
    assert by_name["late"].diverged_at_s > 0.2


@pytest.mark.parametrize("name", ["bad", "late"])
def test_diverged_arm_is_frozen_at_rest(solo, name):
    bad = solo[name]
    assert not bad.stable
    k = int(round(bad.diverged_at_s / H_S))
    q, qd = bad.traces.q, bad.traces.qd
    assert np.isfinite(q).all()
    np.testing.assert_array_equal(qd[k + 1 :], 0.0)
    np.testing.assert_array_equal(q[k + 1 :], np.broadcast_to(q[k + 1], q[k + 1 :].shape))
    np.testing.assert_array_equal(bad.traces.current_a[k + 1 :], 0.0)


STATE_SERIES = ("time_s", "q", "qd", "q_desired", "end_point_desired", "error_m")
INPUT_SERIES = ("current_a", "torque_measured_nm", "disturbance_estimate_nm", "inertia_estimate")


def _blocks(scenarios, block_steps):
    """simulate(..., on_block=...) with a copy of every block, and the results."""
    blocks = []

    def keep(block):
        copies = {name: np.array(getattr(block, name)) for name in STATE_SERIES + INPUT_SERIES}
        blocks.append(dataclasses.replace(block, **copies))

    return simulate(scenarios, keep_traces=True, on_block=keep, block_steps=block_steps), blocks


def test_trace_blocks_hold_every_row_once_as_the_traces_have_it():
    order = ("pd", "late", "bad", "good")  # the batch puts AFC's arms first: blocks name them by this order
    scenarios = {"good": GOOD_AFC, "bad": BAD_AFC, "late": LATE_AFC, "pd": PD}
    batch = [scenarios[name] for name in order]
    results, blocks = _blocks(batch, block_steps=97)
    n_steps = round(BATCH_DURATION_S / H_S)
    assert [b.start for b in blocks] == list(range(0, n_steps, 97))
    for block, following in zip(blocks, blocks[1:] + [None]):
        assert sorted(block.scenarios) == [0, 1, 2, 3]
        states, inputs = len(block.time_s), len(block.current_a)
        assert states == inputs + (1 if following is None else 0)  # the last block ends with the final state
        if following is not None:
            assert following.start == block.start + inputs
    for position, name in enumerate(order):
        traces = results[position].traces
        for series in STATE_SERIES + INPUT_SERIES:
            rows = [getattr(b, series) for b in blocks]
            if series not in ("time_s", "q_desired", "end_point_desired"):  # per arm: this scenario's column
                rows = [r[:, b.scenarios.index(position)] for r, b in zip(rows, blocks, strict=True)]
            joined, expected = np.concatenate(rows), getattr(traces, series)
            if expected is None:  # PD has no estimates: its columns are NaN
                assert np.isnan(joined).all(), (name, series)
            else:
                np.testing.assert_array_equal(joined, expected, err_msg=f"{name} {series}")
    for streamed, plain in zip(results, simulate(batch, keep_traces=True), strict=True):  # bit for bit
        assert (streamed.stable, streamed.diverged_at_s, streamed.metrics) == (
            plain.stable, plain.diverged_at_s, plain.metrics)
        for series, value in _trace_arrays(streamed.traces).items():
            np.testing.assert_array_equal(value, getattr(plain.traces, series), err_msg=series)


def test_trace_blocks_hand_over_only_rows_that_no_later_divergence_cuts():
    """Diverged at step d, a scenario simulated its states before d and its inputs before d−1: a block
    handed over before the divergence was known holds no row after those."""
    results, blocks = _blocks([BAD_AFC, LATE_AFC, GOOD_AFC], block_steps=13)
    for position, result in enumerate(results[:2]):
        assert not result.stable
        d = round(result.diverged_at_s / H_S)
        for block in blocks:
            arm = block.scenarios.index(position)
            if block.diverged_at_s[arm] is None:
                assert block.start + len(block.current_a) <= d - 1
            else:
                assert block.diverged_at_s[arm] == result.diverged_at_s
    late = [b.diverged_at_s[b.scenarios.index(1)] for b in blocks]
    assert None in late and late[-1] is not None  # LATE_AFC diverges after some blocks were handed over


def test_blocks_need_no_traces_and_change_no_result():
    scenario = Scenario(controller=AFCGains(), disturbances=ALL, simulation=_settings(0.3))
    seen = []
    (streamed,) = simulate([scenario], on_block=lambda block: seen.append(len(block.current_a)))
    (plain,) = simulate([scenario])
    assert streamed.traces is None and streamed.metrics == plain.metrics
    assert sum(seen) == 300 and len(seen) == 1  # 300 steps: one block of BLOCK_STEPS at most


def test_unstable_afc_diverges_under_constant_torque():
    scenario = Scenario(controller=AFCGains(c=1.5), disturbances=(ConstantTorque(),), simulation=_settings(1.0))
    (result,) = simulate([scenario])
    assert not result.stable and result.metrics is None
    assert 0.0 < result.diverged_at_s < 1.0


# --- what the controller sees -------------------------------------------------------------------


def test_measurement_carries_only_sensor_signals():
    assert [f.name for f in dataclasses.fields(Measurement)] == ["q", "qd", "qdd", "torque"]


@pytest.mark.parametrize("controller", CONTROLLERS.names())
def test_controller_never_sees_the_disturbance(monkeypatch, controller):
    """Record every call into each registered controller: its inputs are the true sensor readings
    only, and its object holds no disturbance and no MjData but its own dynamics model's."""
    calls: list[tuple[object, Measurement, object]] = []
    cls = CONTROLLERS.get(controller)
    original = cls.currents

    def spy(self, m, ref):
        # copies: the loop may hand the controller views of its live state
        frozen_m = Measurement(*(np.array(getattr(m, f.name)) for f in dataclasses.fields(Measurement)))
        calls.append((self, frozen_m, np.array(ref.q)))
        return original(self, m, ref)

    monkeypatch.setattr(cls, "currents", spy)
    # 1 N m: small enough that every controller keeps to the path (CTC's error is H⁻¹ Td / Kp)
    scenario = Scenario(controller=cls.parameters(), disturbances=(ConstantTorque(torque_nm=(1.0, 1.0)),),
                        simulation=_settings(0.3))
    (result,) = simulate([scenario], keep_traces=True)
    assert result.stable
    tr = result.traces
    n = len(tr.current_a)
    assert len(calls) == n
    controller_object = calls[0][0]
    for value in vars(controller_object).values():
        assert not isinstance(value, DisturbanceSet | mujoco.MjData | Disturbance)
    dynamics = getattr(controller_object, "dynamics", None)
    for value in vars(dynamics).values() if dynamics is not None else ():
        assert not isinstance(value, DisturbanceSet | Disturbance)
    for k, (_, m, ref_q) in enumerate(calls):
        np.testing.assert_array_equal(m.q[0], tr.q[k])
        np.testing.assert_array_equal(m.qd[0], tr.qd[k])
        np.testing.assert_array_equal(ref_q, tr.q_desired[k])
        if k == 0:
            np.testing.assert_array_equal(m.qdd, 0.0)
            np.testing.assert_array_equal(m.torque, 0.0)
        else:
            np.testing.assert_allclose(m.qdd[0], (tr.qd[k] - tr.qd[k - 1]) / H_S, rtol=1e-12, atol=1e-9)
            # the joint-torque sensor reads the motor only (Kt I), not the 1 N m disturbance
            np.testing.assert_allclose(m.torque[0], cf.KT * tr.current_a[k - 1], rtol=1e-12, atol=1e-12)


def test_pd_current_is_the_pd_law_on_the_oracle_reference():
    scenario = Scenario(controller=PDGains(), disturbances=ALL, simulation=_settings(1.0))
    (result,) = simulate([scenario], keep_traces=True)
    tr = result.traces
    n = len(tr.current_a)
    q_ref, qd_ref, _ = cf.joint_reference(np.arange(n) * H_S)
    expected = (700.0 * (q_ref - tr.q[:n]) + 2.5 * (qd_ref - tr.qd[:n])) / cf.KT
    np.testing.assert_allclose(tr.current_a, expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(tr.torque_measured_nm, cf.KT * tr.current_a, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(tr.q[0], q_ref[0], atol=1e-12)  # starts on the path ...
    np.testing.assert_allclose(tr.qd[0], qd_ref[0], atol=1e-12)  # ... with the path's velocity


# --- conservation -------------------------------------------------------------------------------


def test_free_arm_conserves_energy_and_shoulder_momentum():
    """No control, no disturbance, RK4 at 1 ms for 2 s: 0.5 q'^T H q' and (H q')_1 are conserved
    (the shoulder axis is fixed and frictionless, so the arm's angular momentum about it is)."""
    model = load_arm_model()
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4 and model.opt.timestep == 0.001
    data = mujoco.MjData(model)
    data.qpos[:] = [0.3, 0.9]
    data.qvel[:] = [2.0, -3.0]
    data.ctrl[:] = 0.0
    full = np.zeros((2, 2))
    energy, momentum, elbow = [], [], []
    for _ in range(2001):
        elbow.append(data.qpos[1])
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full)
        energy.append(0.5 * data.qvel @ full @ data.qvel)
        momentum.append((full @ data.qvel)[0])
        mujoco.mj_step(model, data)
    energy, momentum = np.array(energy), np.array(momentum)
    assert data.time == pytest.approx(2.001)
    assert np.ptp(elbow) > 1.0  # the elbow really swung: energy moved between the links
    np.testing.assert_allclose(energy, energy[0], rtol=1e-6)
    np.testing.assert_allclose(momentum, momentum[0], rtol=1e-6)
    # the closed-form energy agrees with MuJoCo's to the oracle's tolerance on H
    assert cf.kinetic_energy(data.qpos, data.qvel) == pytest.approx(energy[-1], rel=1e-5)


# --- physics of the closed loop -----------------------------------------------------------------


def _step_balance(traces, disturbances, payload):
    """Residual of (sensor torque + disturbance) - (H q'' + c) over each step k-1 -> k, k = 1..n,
    with q'' = (q'_k - q'_{k-1}) / h and H, c, J, spring at the step's midpoint (error O(h^2))."""
    n = len(traces.current_a)
    k = np.arange(1, n + 1)
    qdd = (traces.qd[k] - traces.qd[k - 1]) / H_S
    q_mid = 0.5 * (traces.q[k] + traces.q[k - 1])
    qd_mid = 0.5 * (traces.qd[k] + traces.qd[k - 1])
    t_start = traces.time_s[k - 1]
    torque = np.zeros((n, 2))
    force = np.zeros((n, 2))
    for d in disturbances:
        if isinstance(d, ConstantTorque):
            torque += d.torque_nm
        elif isinstance(d, HarmonicForce):
            force[:, 0] += d.amplitude_n * np.sin(d.frequency_rad_s * t_start)  # held from t_{k-1}
        elif isinstance(d, Spring):
            force += -d.stiffness_n_per_m * (cf.end_point(q_mid) - np.array(d.anchor_m[:2]))
    applied = traces.torque_measured_nm[k - 1] + torque + np.einsum("kji,kj->ki", cf.jacobian(q_mid), force)
    inertial = np.einsum("kij,kj->ki", cf.inertia_matrix(q_mid[:, 1], payload), qdd)
    inertial += cf.coriolis(q_mid, qd_mid, payload)
    return traces.time_s[k], applied - inertial, qdd, q_mid, qd_mid


@pytest.mark.parametrize(
    ("gains", "disturbances", "payload", "tol_all", "t_late", "tol_late"),
    [
        # measured max residual: 2.5e-5 N m overall, 1.7e-9 after 20 ms
        (AFCGains(), (ConstantTorque(),), None, 1e-4, 0.02, 1e-7),
        # 3.3e-4 overall, 2.4e-6 after 0.5 s (PD's lightly damped 1 kHz-sampled mode decays slowly)
        (PDGains(), (ConstantTorque(torque_nm=(-3.0, 4.0)), Spring(anchor_m=(0.3, 0.0)), HarmonicForce()), 0.3,
         1e-3, 0.5, 1e-5),
        # 8.9e-5 overall, 6.2e-7 after 20 ms
        (AFCGains(), (Spring(), HarmonicForce()), 0.3, 3e-4, 0.02, 3e-6),
    ],
    ids=["afc-torque", "pd-all-payload0.3", "afc-spring-harmonic-payload0.3"],
)
def test_closed_loop_obeys_the_equations_of_motion(gains, disturbances, payload, tol_all, t_late, tol_late):
    """Measured torque + disturbance = H q'' + c over every step, by the closed form. The residual
    is the midpoint rule's O(h^2) error on torques of 5-30 N m; a one-step shift of the harmonic
    force alone would leave ~0.03 N m, a 10 % payload error ~1e-3 N m."""
    scenario = Scenario(controller=gains, disturbances=disturbances, payload_mass_kg=payload, simulation=_settings(1.0))
    (result,) = simulate([scenario], keep_traces=True)
    assert result.stable
    t, residual, _, _, _ = _step_balance(result.traces, scenario.disturbances, cf.M_PAYLOAD if payload is None else payload)
    # the sensor is the motor alone; no saturation in these runs
    tr = result.traces
    np.testing.assert_allclose(tr.torque_measured_nm, cf.KT * tr.current_a, rtol=1e-12, atol=1e-12)
    assert np.abs(residual).max() < tol_all
    assert np.abs(residual[t >= t_late]).max() < tol_late


AFC_TORQUE_DURATION_S = 2.0


@pytest.fixture(scope="module")
def afc_torque():
    scenario = Scenario(controller=AFCGains(c=0.8), disturbances=(ConstantTorque(torque_nm=(10.0, 10.0)),),
                        simulation=_settings(AFC_TORQUE_DURATION_S))
    (result,) = simulate([scenario], keep_traces=True)
    assert result.stable
    return result


def test_afc_disturbance_estimate_is_the_lumped_load(afc_torque):
    """AFC's Td*(t_k) = Tq_{k-1} - IN q''_meas. The arm obeys Tq + Td = H q'' + c (Td = +10 N m in
    qfrc_applied), so Td* = -Td + (H - IN) q'' + c: the applied disturbance (with the paper's sign,
    eq. 1 puts Td on the load side, Tq = H q'' + h + Td) plus the coupling and Coriolis torques
    that AFC lumps into it. Check that identity with the closed-form H and c."""
    tr = afc_torque.traces
    estimate = tr.disturbance_estimate_nm  # (n, 2), sample k uses the step k-1 -> k
    t, _, qdd, q_mid, qd_mid = _step_balance(tr, (), cf.M_PAYLOAD)
    n = len(estimate)
    k = np.arange(1, n)
    inertia_estimate = tr.inertia_estimate[k]
    h_mid = cf.inertia_matrix(q_mid[: n - 1, 1])
    qdd, q_mid, qd_mid = qdd[: n - 1], q_mid[: n - 1], qd_mid[: n - 1]
    lumped = np.einsum("kij,kj->ki", h_mid, qdd) - inertia_estimate * qdd + cf.coriolis(q_mid, qd_mid)
    predicted = -10.0 + lumped
    late = t[: n - 1] >= 0.5
    # measured: 6e-9 N m after 0.5 s (midpoint-rule error), 2.5e-5 N m in the first steps
    np.testing.assert_allclose(estimate[k][late], predicted[late], rtol=0, atol=1e-7)
    np.testing.assert_allclose(estimate[k], predicted, rtol=0, atol=1e-4)
    np.testing.assert_array_equal(estimate[0], 0.0)  # nothing measured before the first step


def test_afc_disturbance_estimate_settles_on_the_applied_torque(afc_torque):
    """After the transient Td* is within 0.1 N m (1 %) of -10 N m on both joints (measured max
    deviation 0.036 / 0.012 N m, which is the lumped coupling (H - IN) q'' + c of the previous test)."""
    tr = afc_torque.traces
    late = tr.time_s[: len(tr.disturbance_estimate_nm)] >= 0.5
    estimate = tr.disturbance_estimate_nm[late]
    np.testing.assert_allclose(estimate, -10.0, rtol=0, atol=0.1)


def test_afc_inertia_estimate_is_c_times_the_diagonal_of_h(afc_torque):
    tr = afc_torque.traces
    n = len(tr.inertia_estimate)
    expected = 0.8 * np.diagonal(cf.inertia_matrix(tr.q[:n, 1]), axis1=1, axis2=2)
    np.testing.assert_allclose(tr.inertia_estimate, expected, rtol=1e-9, atol=0)


def test_afc_current_is_the_afc_law(afc_torque):
    """I = (IN (Kp e + Kd e') + Kc Td*) / Kt with the paper's Kp = 750, Kd = 500, Kc = 1, no feed-forward."""
    tr = afc_torque.traces
    n = len(tr.current_a)
    q_ref, qd_ref, _ = cf.joint_reference(np.arange(n) * H_S)
    qdd_ref = 750.0 * (q_ref - tr.q[:n]) + 500.0 * (qd_ref - tr.qd[:n])
    expected = (tr.inertia_estimate * qdd_ref + tr.disturbance_estimate_nm) / cf.KT
    np.testing.assert_allclose(tr.current_a, expected, rtol=1e-10, atol=1e-9)
