"""The compiled loop against the numpy path: one set of numbers for every built-in part.

The compiled loop (afc_mujoco.kernel) runs the same laws as the numpy path, compiled by numba. Where
the operations are the same the results are the same bits; sin, cos and sqrt come from different
libraries (numpy's and the C library's through LLVM), so those are held to 1e-12 relative instead.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from afc_mujoco.arms.arm import load_arm
from afc_mujoco.controllers import CONTROLLERS, AFCGains, PDGains
from afc_mujoco.controllers.base import Controller, Measurement, ReferenceSample
from afc_mujoco.disturbances import DISTURBANCES
from afc_mujoco.disturbances.payload import PayloadChange
from afc_mujoco.kernel.law import EngineError
from afc_mujoco.kernel.loop import CHECK_CURRENT, CHECK_MOTION, CHECK_STATE
from afc_mujoco.sensors.settings import PRESETS, ActuatorSettings, SensorSettings
from afc_mujoco.sim import simulation
from afc_mujoco.sim.scenario import Scenario, SimulationSettings
from afc_mujoco.sim.simulation import BatchRun, ScenarioResult

pytest.importorskip("numba")

SHORT = SimulationSettings(duration_s=0.4)
RTOL = 1e-12


def every_disturbance() -> list[tuple]:
    """No disturbance, then each registered kind on its defaults (the payload change inside the run)."""
    kinds: list[tuple] = [()]
    for kind in DISTURBANCES:
        kinds.append((PayloadChange(time_s=0.1),) if kind is PayloadChange else (kind(),))
    return kinds


def field(arm: str = "two_link", actuator: ActuatorSettings | None = None,
          settings: SimulationSettings = SHORT) -> list[Scenario]:
    """Every registered controller (defaults) under every disturbance, one batch."""
    extra = {} if actuator is None else {"actuator": actuator}
    gains = {"three_link": {"c": 0.25}}.get(arm, {})
    scenarios = []
    for cls in CONTROLLERS:
        params = cls.parameters(**{k: v for k, v in gains.items() if hasattr(cls.parameters(), k)})
        for disturbances in every_disturbance():
            scenarios.append(Scenario(arm=load_arm(arm), controller=params, disturbances=disturbances,
                                      simulation=settings, **extra))
    return scenarios


def run(scenarios: list[Scenario], engine: str, keep_traces: bool = True) -> tuple[list[ScenarioResult], str]:
    batch = BatchRun(scenarios, keep_traces=keep_traces, engine=engine)
    results = batch.run()
    return results, batch.engine_used


def assert_same(compiled: list[ScenarioResult], numpy_path: list[ScenarioResult], *, exact: bool) -> None:
    """Same verdicts; metrics, peak currents and every trace equal (exact) or within RTOL."""
    def check(a: object, b: object, err_msg: str = "") -> None:
        if exact:
            np.testing.assert_array_equal(a, b, err_msg=err_msg)
        else:  # relative to the series' scale, so that values crossing zero are held to it too
            scale = float(np.nanmax(np.abs(np.asarray(b, dtype=float)), initial=0.0))
            np.testing.assert_allclose(a, b, rtol=RTOL, atol=RTOL * scale, err_msg=err_msg)

    for position, (a, b) in enumerate(zip(compiled, numpy_path, strict=True)):
        name = f"{position}: {a.scenario.controller_name} / {a.scenario.disturbance_name}"
        assert (a.stable, a.diverged_at_s) == (b.stable, b.diverged_at_s), name
        if b.metrics is not None:
            check(dataclasses.astuple(a.metrics), dataclasses.astuple(b.metrics), err_msg=name)
            check(a.peak_current_a, b.peak_current_a, err_msg=name)
        for trace in dataclasses.fields(b.traces):
            x, y = getattr(a.traces, trace.name), getattr(b.traces, trace.name)
            assert (x is None) == (y is None), f"{name} {trace.name}"
            if y is not None:
                check(x, y, err_msg=f"{name} {trace.name}")


@pytest.fixture(scope="module")
def two_link_field() -> tuple[list[ScenarioResult], list[ScenarioResult]]:
    scenarios = field()
    compiled, used = run(scenarios, "compiled")
    assert used == "compiled"
    numpy_path, used = run(scenarios, "numpy")
    assert used == "numpy"
    return compiled, numpy_path


def test_every_controller_under_every_disturbance_gives_the_numpy_numbers(two_link_field):
    """Every registered controller x every registered disturbance in one batch: the same verdicts, metrics,
    peak currents and traces (1e-12 relative: the track error's cos/sin, the harmonic's sin)."""
    compiled, numpy_path = two_link_field
    assert len(compiled) == len(list(CONTROLLERS)) * (len(list(DISTURBANCES)) + 1) >= 6 * 8
    stable = sum(r.stable for r in numpy_path)
    assert 30 < stable < len(numpy_path)  # some leave the path (CTC, PID under a constant torque): frozen alike
    assert_same(compiled, numpy_path, exact=False)


def test_where_no_libm_function_is_involved_the_bits_are_the_same(two_link_field):
    """The joint angles, velocities, currents and controller signals come from +, −, ×, ÷ and MuJoCo alone
    (the same C library from both paths): bit for bit, whatever the controller or disturbance, save where the
    harmonic force's sin enters the dynamics."""
    compiled, numpy_path = two_link_field
    for a, b in zip(compiled, numpy_path):
        if a.scenario.disturbance_name == "harmonic":
            continue
        for name in ("q", "qd", "current_a", "torque_measured_nm", "disturbance_estimate_nm", "inertia_estimate"):
            x, y = getattr(a.traces, name), getattr(b.traces, name)
            if y is not None:
                np.testing.assert_array_equal(x, y, err_msg=f"{a.scenario.controller_name} {name}")


def test_drive_limits_lag_and_delay_and_control_substeps_are_the_same():
    """A saturating drive (each controller's `commanded` law), a current lag, a delay, a 2 ms control period."""
    actuator = ActuatorSettings(current_limit_a=20.0, current_lag_s=0.0005, delay_s=0.002)
    scenarios = field(actuator=actuator, settings=SimulationSettings(duration_s=0.4, control_substeps=2))
    compiled, used = run(scenarios, "compiled")
    assert used == "compiled"
    assert_same(compiled, run(scenarios, "numpy")[0], exact=False)
    assert any(r.peak_current_a == pytest.approx(20.0) for r in compiled)  # the limit was reached


def test_a_general_arm_with_its_site_track_error_is_the_same():
    """The three-link arm: MuJoCo's site for the end point (`site_track_error`), the resolved reference."""
    scenarios = field(arm="three_link")
    compiled, used = run(scenarios, "compiled")
    assert used == "compiled"
    assert_same(compiled, run(scenarios, "numpy")[0], exact=False)


@pytest.mark.parametrize("substeps", [1, 2])
def test_a_general_arm_in_the_split_step_takes_its_tip_from_the_next_instant_and_gives_the_numpy_bits(
        monkeypatch, substeps):
    """Where the step is split and the tip is MuJoCo's site, the compiled loop runs the next control instant's
    mj_step1 right after the step and reads the tip it places (no mj_kinematics), once the state's speed and
    angles pass the rules (mj_step1 would reset the whole batch on a non-finite state). Beside a stable AFC:
    an arm that breaks the speed rule (c = 1.5, found before the tip), one that breaks the track-error rule
    (PD with tiny gains sags off the path), one that breaks the current rule (kp = 1e9); every bit as the
    numpy path's, with a 1 ms and a 2 ms control period."""
    stops: list[int] = []
    prepare_loop = simulation.prepared_loop

    def recording_stops(parts, *arguments):
        loop = prepare_loop(parts, *arguments)
        assert parts.placed is not None

        def run_steps(*arguments):
            k, where = loop(*arguments)
            stops.append(where)
            return k, where
        return run_steps

    monkeypatch.setattr(simulation, "prepared_loop", recording_stops)
    settings = SimulationSettings(duration_s=1.0, control_substeps=substeps)
    arm = load_arm("three_link")
    scenarios = [Scenario(arm=arm, controller=gains, simulation=settings)
                 for gains in (AFCGains(c=0.25), AFCGains(c=1.5), PDGains(kp=0.01, kd=0.01), AFCGains(c=0.25, kp=1e9))]
    compiled, used = run(scenarios, "compiled")
    assert used == "compiled"
    assert {CHECK_MOTION, CHECK_STATE, CHECK_CURRENT} <= set(stops)
    numpy_path = run(scenarios, "numpy")[0]
    assert [r.stable for r in compiled] == [True, False, False, False]
    assert_same(compiled, numpy_path, exact=True)


def test_an_arm_that_diverges_is_frozen_at_the_same_step_and_its_neighbours_are_untouched():
    """AFC with c = 1.5 diverges (the one-step loop is unstable above c ≈ 0.95); beside it AFC and PD."""
    settings = SimulationSettings(duration_s=2.0)
    scenarios = [Scenario(controller=gains, simulation=settings) for gains in (AFCGains(), AFCGains(c=1.5), PDGains())]
    for keep_traces in (True, False):
        compiled, _ = run(scenarios, "compiled", keep_traces=keep_traces)
        numpy_path, _ = run(scenarios, "numpy", keep_traces=keep_traces)
        assert [r.stable for r in compiled] == [True, False, True]
        assert compiled[1].diverged_at_s == numpy_path[1].diverged_at_s
        for a, b in zip(compiled, numpy_path):
            assert a.metrics == b.metrics or (a.metrics is not None and np.allclose(
                dataclasses.astuple(a.metrics), dataclasses.astuple(b.metrics), rtol=RTOL, atol=0))
        if keep_traces:
            assert_same(compiled, numpy_path, exact=False)


@pytest.mark.parametrize(("integrator", "substeps", "delay_s"),
                         [("rk4", 1, 0.0), ("rk4", 2, 0.003), ("euler", 1, 0.003), ("implicit", 1, 0.0),
                          ("implicitfast", 2, 0.0)])
def test_the_split_step_reads_the_plants_inertia_and_gives_the_numpy_numbers(integrator, substeps, delay_s):
    """Where no per-step disturbance changes the model and the sensors are ideal, the compiled loop splits each
    control instant's mj_step around the controls (mj_step1, then the rest), and AFC, TDC and DOB read H from
    the plant's d.M instead of computing it on their own MjData. The numpy path never splits: the same bits
    for every integrator, with a delayed drive, a 2 ms control period, an arm frozen at a control instant
    (AFC kp = 1e9 breaks the current rule within 6 ms: the plant is stepped from its new state) and one that
    leaves the path later (c = 1.5)."""
    settings = SimulationSettings(duration_s=0.4, integrator=integrator, control_substeps=substeps)
    scenarios = [s for s in field(actuator=ActuatorSettings(delay_s=delay_s), settings=settings)
                 if s.disturbance_name != "payload"]
    scenarios += [dataclasses.replace(scenarios[0], controller=AFCGains(kp=1e9)),
                  dataclasses.replace(scenarios[0], controller=AFCGains(c=1.5))]
    batch = BatchRun(scenarios, keep_traces=True, engine="compiled")
    compiled = batch.run()
    numpy_path = run(scenarios, "numpy")[0]
    readers = {controller.name: controller for _, controller in batch.controllers if controller.name in
               ("afc", "tdc", "dob")}
    assert set(readers) == {"afc", "tdc", "dob"} and all(d.handle.plant_fresh[0] for d in batch.plant_dynamics)
    for controller in readers.values():  # never computed H on its own MjData
        assert not controller.dynamics.data.xpos.any() and not controller.dynamics.data.M.any()
    assert not compiled[-2].stable and compiled[-2].diverged_at_s == numpy_path[-2].diverged_at_s <= 0.006
    assert_same(compiled, numpy_path, exact=False)
    for a, b in zip(compiled, numpy_path):
        if a.scenario.disturbance_name != "harmonic":
            for name in ("q", "qd", "current_a", "disturbance_estimate_nm", "inertia_estimate"):
                x, y = getattr(a.traces, name), getattr(b.traces, name)
                if y is not None:
                    np.testing.assert_array_equal(x, y, err_msg=f"{a.scenario.controller_name} {name}")


def test_a_per_step_change_of_the_model_or_measured_angles_keep_the_controllers_own_inertia():
    """A payload that changes mid-run (mj_setConst before a step) or a sensor chain: no split, H computed by the
    controller, as on the numpy path."""
    payload = [Scenario(controller=AFCGains(), disturbances=(PayloadChange(time_s=0.1),), simulation=SHORT)]
    sensed = [Scenario(controller=AFCGains(), sensors=PRESETS["lab"][0], simulation=SHORT)]
    for scenarios in (payload, sensed):
        batch = BatchRun(scenarios, engine="compiled")
        batch.run()
        (dynamics,) = batch.plant_dynamics
        assert batch.engine_used == "compiled" and not dynamics.handle.plant_fresh[0] and dynamics.data.M.any()


class _PythonPD(Controller):
    """A user's controller with no compiled form: PD written in plain numpy."""

    name = "python_pd_test"
    label = "PD (Python)"
    color = (0, 0, 0)
    parameters = PDGains

    def currents(self, m: Measurement, ref: ReferenceSample) -> np.ndarray:
        return (700.0 * (ref.q - m.q) + 2.5 * (ref.qd - m.qd)) / self.context.kt


def test_a_controller_without_a_compiled_form_runs_on_the_numpy_path_and_compiled_says_why():
    scenario = Scenario(controller=PDGains(), simulation=SHORT)
    batch = BatchRun([scenario])
    assert batch.run()[0].stable and batch.engine_used == "compiled"
    user = BatchRun([scenario])
    user.controllers = [(user.controllers[0][0], _PythonPD(user.controllers[0][1].params,
                                                           user.controllers[0][1].context))]
    (result,) = user.run()
    assert user.engine_used == "numpy"
    (builtin,) = BatchRun([scenario], engine="numpy").run()
    np.testing.assert_allclose(result.metrics.mean_error_m, builtin.metrics.mean_error_m, rtol=1e-9)
    insist = BatchRun([scenario], engine="compiled")
    insist.controllers = user.controllers
    with pytest.raises(EngineError, match="controller 'python_pd_test' has no compiled form"):
        insist.run()



def _law_of_many_arguments(q, qd, qdd, torque, q_ref, qd_ref, qdd_ref, a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10,
                           a11, a12, a13, a14, a15, a16, a17, a18, a19, a20, a21, a22, a23):  # 31
    return a23


def _law_of_star_arguments(q, qd, qdd, torque, q_ref, qd_ref, qdd_ref, *rest):
    return rest[-1]


@pytest.mark.parametrize(("currents", "says"), [(_law_of_many_arguments, "takes 31 arguments"),
                                                (_law_of_star_arguments, "takes \\*args")])
def test_a_law_the_loop_cannot_inline_is_refused_with_the_reason(currents, says):
    """A law is inlined into the loop (kernel/law.py): a call of more than 30 arguments, or with *args, cannot be."""
    from afc_mujoco.kernel.loop import LoopParts, source_of
    from afc_mujoco.sim.tracking import two_link_track_error

    parts = LoopParts(currents=(currents,), commanded=(None,), appliers=(), tracking=two_link_track_error,
                      traced=False, signals=((False, False),), measured=False)
    with pytest.raises(EngineError, match=f"_law_of_.*{says}"):
        source_of(parts)



def _law_of_an_in_place_name(q, qd, qdd, torque, q_ref, qd_ref, qdd_ref, kt, current):
    np.subtract(q_ref, q, current)
    current /= kt
    return current


def test_a_law_with_an_in_place_operator_on_a_name_is_refused_before_numba_can_drop_it():
    """numba's dead-code pass after inlining drops `x op= y` where it cannot see that x is an argument's array
    (kernel/law.py): the compiled loop refuses such a law, naming the line and what to write instead."""
    from afc_mujoco.kernel.law import refuse_in_place_names

    with pytest.raises(EngineError, match=r"_law_of_an_in_place_name \(test_kernel.py:\d+\) writes `current /= kt`: "
                                          r"write np.divide\(current, kt, current\)"):
        refuse_in_place_names(_law_of_an_in_place_name)
    refuse_in_place_names(_law_of_many_arguments)  # no in-place operator: accepted



def test_the_bounds_loops_agree_with_their_numpy_forms_on_every_kind_of_value():
    """`within` and `at_most` are primitives (numpy: max and min; numba: a loop): the two forms, both called from
    Python here, agree on values at, inside and outside the bound, signed zeros, infinities and NaN."""
    from afc_mujoco.kernel.steps import _at_most_loop, _within_loop, at_most, within

    rng = np.random.default_rng(3)
    special = np.array([0.0, -0.0, 2.0, -2.0, np.nextafter(2.0, 3.0), -np.nextafter(2.0, 3.0), np.inf, -np.inf, np.nan])
    for _ in range(300):
        values = rng.uniform(-2.0, 2.0, size=(int(rng.integers(1, 4)), int(rng.integers(1, 4))))
        if rng.random() < 0.7:
            values.flat[rng.integers(values.size)] = rng.choice(special)
        assert _within_loop(values, 2.0) == within(values, 2.0), values
        assert _at_most_loop(values.reshape(-1), 2.0) == at_most(values.reshape(-1), 2.0), values


def test_the_fused_loops_give_the_bits_of_their_numpy_forms():
    """`cos_sin`, `widen` and `difference_quotient` are primitives (numpy: a ufunc per operation; numba: one loop):
    both forms, compiled and from Python, give the same bits, on angles of every size (where LLVM's one sincos
    call must be libm's cos and sin) and on peaks with NaN, signed zeros and infinities."""
    import numba

    from afc_mujoco.kernel.law import register_laws
    from afc_mujoco.kernel.steps import (
        _cos_sin_loop,
        _difference_quotient_loop,
        _widen_loop,
        cos_sin,
        difference_quotient,
        widen,
    )

    register_laws()
    rng = np.random.default_rng(5)
    angles = np.concatenate([rng.uniform(-7.0, 7.0, 200_000), rng.uniform(-1e6, 1e6, 2_000),
                             10.0 ** rng.uniform(-300, 300, 2_000),
                             [0.0, -0.0, np.pi, -np.pi / 2, 1e300, np.inf, -np.inf, np.nan]]).reshape(2, -1)
    with np.errstate(invalid="ignore"):  # cos and sin of ±inf: NaN
        expected = np.cos(angles), np.sin(angles)
    for form in (numba.njit(_cos_sin_loop), numba.njit(lambda a, c, s: cos_sin(a, c, s)), cos_sin):
        got = np.empty_like(angles), np.empty_like(angles)
        with np.errstate(invalid="ignore"):
            form(angles, *got)
        for a, b in zip(got, expected):
            np.testing.assert_array_equal(a.view(np.int64), b.view(np.int64))  # bits: signed zeros and NaN too

    special = np.array([0.0, -0.0, 1.0, -1.0, np.inf, -np.inf, np.nan])
    values = rng.choice(special, size=(400, 3)) * rng.uniform(0.5, 2.0, size=(400, 3))
    for form in (numba.njit(_widen_loop), numba.njit(lambda h, lo, v: widen(h, lo, v))):
        high, low, high_np, low_np = (rng.choice(special, size=(400, 3)) for _ in range(4))
        high_np[:], low_np[:] = high, low
        form(high, low, values)
        widen(high_np, low_np, values)
        np.testing.assert_array_equal(high, high_np)  # (NaN where both are NaN; 0.0 and -0.0 compare equal)
        np.testing.assert_array_equal(low, low_np)

    x, last = rng.normal(size=(5, 2)), rng.normal(size=(5, 2))
    last_np, out_np = last.copy(), np.empty((5, 2))
    difference_quotient(x, last_np, 1e-3, out_np)
    for form in (_difference_quotient_loop, numba.njit(_difference_quotient_loop)):
        mine_last, out = last.copy(), np.empty((5, 2))
        form(x, mine_last, 1e-3, out)
        np.testing.assert_array_equal(out.view(np.int64), out_np.view(np.int64))
        np.testing.assert_array_equal(mine_last, x)
    np.testing.assert_array_equal(last_np, x)


def _refcount_calls(compiled) -> int:
    """Calls of NRT_incref / NRT_decref in the LLVM of a compiled function and what it calls (not in its Python
    wrapper, which unboxes the arguments)."""
    (ir,) = compiled.inspect_llvm().values()
    bodies = [body for body in ir.split("\ndefine ")[1:] if "cpython" not in body.split("(", 1)[0]]
    return sum(len(re.findall(r"call void @NRT_(?:incref|decref)", body)) for body in bodies)


def test_borrowed_arrays_are_the_callers_arrays_without_reference_counts():
    """`borrowed` (kernel/borrow.py): inside, views and tuple reads of the caller's arrays read and write the
    same memory and make no NRT_incref/decref (LLVM folds them away, as the meminfo is null); the Python
    objects' reference counts are as before the calls (nothing leaked, nothing freed twice)."""
    import numba

    from afc_mujoco.kernel.borrow import borrowed

    @numba.njit
    def _write(t):
        a, (n, b) = t
        view = a[1:]
        view[0] = n
        b[:] = 2.0
        return a.sum() + b[1:].sum()

    @numba.njit
    def counted(t):
        return _write(t)

    @numba.njit
    def lent(t):
        return _write(borrowed(t))

    a, b = np.zeros(4), np.zeros(3)
    before = sys.getrefcount(a), sys.getrefcount(b)
    assert counted((a, (5, b))) == 9.0
    a[:], b[:] = 0.0, 0.0
    for _ in range(3):
        assert lent((a, (5, b))) == 9.0
    np.testing.assert_array_equal(a, [0.0, 5.0, 0.0, 0.0])
    np.testing.assert_array_equal(b, [2.0, 2.0, 2.0])
    assert (sys.getrefcount(a), sys.getrefcount(b)) == before
    assert _refcount_calls(counted) > 0  # the check can see them
    assert _refcount_calls(lent) == 0


SENSORS = [
    PRESETS["lab"][0],  # encoder, differenced velocity, low-passed acceleration, noisy filtered torque, delay
    SensorSettings(angle_noise_rad=1e-4, velocity_noise_rad_s=1e-3, torque_noise_nm=0.05, seed=7),
    SensorSettings(velocity="observer", acceleration="observer", observer_bandwidth_hz=40.0, angle="encoder"),
    SensorSettings(acceleration="lowpass", acceleration_order=3, matched_filter=True, torque_order=1,
                   angle_bias_rad=1e-3, torque_bias_nm=0.1, delay_periods=2),
]


def test_the_sensor_chain_runs_compiled_with_the_numpy_numbers():
    """Noise (numpy's generators, refilled from Python every 1,024 instants), encoders, observers, filters,
    delays, each beside the others in one batch, with the lab drive, a 2 ms control period: the same numbers."""
    _, lab_drive = PRESETS["lab"]
    settings = SimulationSettings(duration_s=2.5, control_substeps=2)  # 1,250 instants: one refill
    scenarios = [Scenario(controller=gains, sensors=sensors, actuator=lab_drive, disturbances=disturbances,
                          simulation=settings)
                 for sensors in SENSORS for gains in (AFCGains(), PDGains())
                 for disturbances in every_disturbance()[:3]]
    compiled, used = run(scenarios, "compiled")
    assert used == "compiled"
    numpy_path, _ = run(scenarios, "numpy")
    assert all(r.traces.acceleration_measured is not None for r in compiled)
    assert_same(compiled, numpy_path, exact=False)


def test_a_bad_engine_name_is_one_line_and_exit_2(tmp_path):
    for args, env in ((["--engine", "turbo", "bench"], {}), (["bench"], {"AFC_MUJOCO_ENGINE": "turbo"})):
        done = subprocess.run([sys.executable, "-m", "afc_mujoco", *args, "--out", str(tmp_path / "out")],
                              capture_output=True, text=True, env={**os.environ, **env})
        assert done.returncode == 2, done.stderr
        assert done.stderr.count("\n") == 1 and "not one of auto, compiled, numpy" in done.stderr
        assert "Traceback" not in done.stderr
        assert ("--engine 'turbo'" if env == {} else "AFC_MUJOCO_ENGINE='turbo'") in done.stderr  # what said it


def test_a_users_law_controller_runs_compiled_with_the_numbers_of_its_python_twin(run_cli, tmp_path):
    """benchmarks/examples/critical_pd_compiled.py (a LawController in the user's own file) runs in the
    compiled loop, and gives the bits of the Python-path controller benchmarks/examples/critical_pd.py."""
    from afc_mujoco.controllers import CONTROLLERS

    examples = Path(__file__).resolve().parent.parent / "benchmarks" / "examples"
    compiled_cls = CONTROLLERS.get(f"{examples / 'critical_pd_compiled.py'}:CriticalPDCompiled")
    python_cls = CONTROLLERS.get(f"{examples / 'critical_pd.py'}:CriticalPD")
    for disturbances in every_disturbance()[:3]:
        law_run = BatchRun([Scenario(controller=compiled_cls.parameters(kp=900.0), disturbances=disturbances,
                                     simulation=SHORT)], keep_traces=True)
        (by_law,) = law_run.run()
        assert law_run.engine_used == "compiled"
        plain_run = BatchRun([Scenario(controller=python_cls.parameters(kp=900.0), disturbances=disturbances,
                                       simulation=SHORT)], keep_traces=True)
        (by_python,) = plain_run.run()
        assert plain_run.engine_used == "numpy"
        np.testing.assert_array_equal(by_law.traces.current_a, by_python.traces.current_a)
        np.testing.assert_array_equal(by_law.traces.q, by_python.traces.q)
    reference = f"{examples / 'critical_pd_compiled.py'}:CriticalPDCompiled"
    code, out, err = run_cli("--engine", "compiled", "run", "--controller", reference, "--duration", "0.3",
                             "--no-record", "--out", str(tmp_path / "run"))
    assert code == 0, err


def test_without_numba_every_command_runs_on_the_numpy_path_and_compiled_says_how_to_get_it(tmp_path):
    """numba blocked in a fresh process (as if the `fast` extra were not installed): bench runs and gives the
    same metrics as with it; asking for the compiled engine is one line naming the extra, exit 2."""
    blocked = "import sys; sys.modules['numba'] = None; from afc_mujoco.cli.entry import main; main()"
    args = ["bench", "--duration", "0.3", "--no-record", "--out"]
    without = subprocess.run([sys.executable, "-c", blocked, *args, str(tmp_path / "without")],
                             capture_output=True, text=True)
    assert without.returncode == 0, without.stderr
    with_numba = subprocess.run([sys.executable, "-m", "afc_mujoco", "--engine", "compiled", *args,
                                 str(tmp_path / "with")], capture_output=True, text=True)
    assert with_numba.returncode == 0, with_numba.stderr
    def metrics(folder: str) -> list:
        cases = json.loads((tmp_path / folder / "results.json").read_text())["cases"]
        return [(c["controller"], c["disturbance"], c["mean_error_m"], c["max_error_m"]) for c in cases]

    assert [m[:2] for m in metrics("without")] == [m[:2] for m in metrics("with")]
    for a, b in zip(metrics("without"), metrics("with")):
        np.testing.assert_allclose(a[2:], b[2:], rtol=1e-12)
    insist = subprocess.run([sys.executable, "-c", blocked, "--engine", "compiled", *args, str(tmp_path / "x")],
                            capture_output=True, text=True)
    assert insist.returncode == 2
    assert insist.stderr.strip() == ("afc-mujoco: error: the compiled engine needs numba: "
                                     "pip install 'afc-mujoco[fast]'")


def test_compiling_a_loop_is_timed_apart_and_said_on_a_terminal_only(monkeypatch, capsys):
    """prepared_loop calls the loop once with no step (k0 = k1 = 0), which compiles it where its machine code
    is not cached: that time goes to compile_time_s, and a terminal is told; a cached loop adds nothing."""
    from afc_mujoco.kernel import loop as loop_module

    calls = []

    def fake_loop(*arguments):
        calls.append(arguments)
        return 0, 0

    class Terminal:
        def __init__(self, tty):
            self.tty, self.text = tty, ""

        def isatty(self):
            return self.tty

        def write(self, text):
            self.text += text

        def flush(self):
            pass

    for cached, tty in ((False, True), (False, False), (True, True)):
        monkeypatch.setattr(loop_module, "_compiled_loop", lambda parts, cached=cached: (fake_loop, cached))
        stderr = Terminal(tty)
        monkeypatch.setattr(sys, "stderr", stderr)
        before = loop_module.compile_time_s()
        assert loop_module.prepared_loop(None, "a", "b") is fake_loop
        assert calls[-1] == (0, 0, "a", "b")
        assert (loop_module.compile_time_s() > before) is not cached
        assert ("compiling the simulation loop for these parts, once" in stderr.text) is (tty and not cached)
