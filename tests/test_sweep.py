"""Sweeps: grid specification and its errors, batch planning, per-scenario payload and the inertia
model, fault isolation in a batch, result files, Ctrl-C and --resume, figures, the command line."""

from __future__ import annotations

import csv
import json
import multiprocessing
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import interrupted_sweep

from afc_mujoco.arms.model import ArmVariant, build_batch
from afc_mujoco.controllers import CONTROLLERS, AFCGains
from afc_mujoco.controllers.dynamics import DynamicsModel
from afc_mujoco.outputs import FolderTaken
from afc_mujoco.results import json_text
from afc_mujoco.sim.scenario import INTEGRATORS, Scenario, SimulationSettings
from afc_mujoco.sim.simulation import simulate
from afc_mujoco.sweep.executors import Batch, LocalExecutor, SweepWorkerDied, plan_batches, run_batch
from afc_mujoco.sweep.parameters import SweepError, parameters, scenarios_of
from afc_mujoco.sweep.run import METRICS, SweepInterrupted, run_sweep
from afc_mujoco.sweep.spec import build_spec, load_spec_file

SHORT = "duration_s=0.3"


def values(spec, name):
    return [p[name] for p in spec.points()]


# --- the grid -----------------------------------------------------------------------------------


def test_ranges_lists_and_log_ranges():
    assert build_spec(params=["afc.c=0.1:0.3:3"]).grids[0].axes == (("afc.c", (0.1, 0.2, 0.3)),)
    assert build_spec(params=["afc.c=0.4,0.8,1.2"]).grids[0].axes == (("afc.c", (0.4, 0.8, 1.2)),)
    assert build_spec(params=["timestep_s=0.0005:0.002:3:log"]).grids[0].axes == (
        ("timestep_s", (0.0005, 0.001, 0.002)),)
    assert build_spec(params=["afc.feedforward=true,false"]).grids[0].axes == (("afc.feedforward", (True, False)),)
    assert build_spec(params=["torque.torque_nm=10;5,3"]).grids[0].axes == (
        ("torque.torque_nm", ((10.0, 5.0), (3.0,))),)  # a vector; one number is every joint's (in the Scenario)


def test_grid_is_the_product_last_parameter_fastest():
    spec = build_spec(params=["afc.c=0.4,0.8", "disturbance=none,torque", "payload_mass_kg=0.1,0.3"])
    assert [(p["afc.c"], p["disturbance"], p["payload_mass_kg"]) for p in spec.points()] == [
        (c, d, m) for c in (0.4, 0.8) for d in ("none", "torque") for m in (0.1, 0.3)]


def test_parameters_that_do_not_apply_are_blank_and_not_duplicated():
    points = build_spec(params=["controller=afc,pd", "afc.c=0.4,0.8", "disturbance=none,spring"]).points()
    assert len(points) == 2 * 2 + 2  # PD does not multiply by c
    pd = [p for p in points if p["controller"] == "pd"]
    assert all(p["afc.c"] is None and p["afc.kc"] is None and p["pd.kp"] == 700.0 for p in pd)
    assert all(p["pd.kp"] is None for p in points if p["controller"] == "afc")
    none = [p for p in points if p["disturbance"] == "none"]
    assert all(p["spring.stiffness_n_per_m"] is None and p["spring.anchor_m"] is None for p in none)
    assert all(p["spring.stiffness_n_per_m"] == 250.0 for p in points if p["disturbance"] == "spring")


def test_every_scenario_parameter_reaches_the_scenario():
    spec = build_spec(params=[
        "controller=afc", "afc.c=0.7", "afc.kc=0.9", "afc.kp=600", "afc.kd=400", "afc.feedforward=true",
        "afc.model=nominal", "timestep_s=0.002", "integrator=euler", "duration_s=3", "payload_mass_kg=0.4",
        "disturbance=torque+harmonic+spring", "torque.torque_nm=4", "harmonic.amplitude_n=9",
        "harmonic.frequency_rad_s=3", "harmonic.direction=0;1", "spring.stiffness_n_per_m=120",
        "spring.anchor_m=0.2;0.05",
    ])
    (scenario,) = scenarios_of(spec.points())
    assert scenario.controller == AFCGains(kp=600, kd=400, c=0.7, kc=0.9, feedforward=True, model="nominal")
    assert scenario.simulation == SimulationSettings(timestep_s=0.002, integrator="euler", duration_s=3.0)
    assert scenario.payload_mass_kg == 0.4
    kinds = {d.name: d for d in scenario.disturbances}
    assert kinds["torque"].torque_nm == (4.0, 4.0)
    assert kinds["harmonic"].amplitude_n == 9 and kinds["harmonic"].frequency_rad_s == 3
    np.testing.assert_allclose(kinds["harmonic"].direction, (0.0, 1.0, 0.0), atol=1e-15)  # (x, y) -> (x, y, 0)
    assert kinds["spring"].stiffness_n_per_m == 120 and kinds["spring"].anchor_m == (0.2, 0.05, 0.0)
    pd = scenarios_of(build_spec(params=["controller=pd", "pd.kp=500", "pd.kd=3"]).points())[0]
    assert (pd.controller.kp, pd.controller.kd) == (500.0, 3.0)


def test_old_names_are_aliases_of_the_new_ones(tmp_path):
    old = ["controller=afc,pd", "c=0.5", "kc=0.9", "inertia_model=nominal", "pd_kd=3", "disturbance=torque",
           "torque_nm=4"]
    new = ["controller=afc,pd", "afc.c=0.5", "afc.kc=0.9", "afc.model=nominal", "pd.kd=3", "disturbance=torque",
           "torque.torque_nm=4"]
    spec = build_spec(params=old)
    assert [name for name, _ in spec.grids[0].axes] == ["controller", "afc.c", "afc.kc", "afc.model", "pd.kd",
                                                        "disturbance", "torque.torque_nm"]
    points = spec.points()
    assert points == build_spec(params=new).points()  # the same scenarios, hence the same fingerprint
    assert all(set(p) == set(parameters()) for p in points)  # results and CSV columns: new names only
    assert not {"c", "kc", "inertia_model", "pd_kd", "torque_nm"} & set(parameters())
    afc, pd = scenarios_of(points)
    assert afc.controller == AFCGains(c=0.5, kc=0.9, model="nominal") and pd.controller.kd == 3.0
    assert afc.disturbances[0].torque_nm == (4.0, 4.0)
    path = tmp_path / "old.toml"
    path.write_text('[grid]\ncontroller = ["afc", "pd"]\nc = 0.5\nkc = 0.9\ninertia_model = "nominal"\n'
                    'pd_kd = 3\ndisturbance = "torque"\ntorque_nm = 4\n[figures]\nline = "c"\n')
    from_file = load_spec_file(path)
    assert from_file.points() == points and from_file.figures.lines == ("afc.c",)
    with pytest.raises(SweepError, match="^--param: parameter 'afc.c' given twice$"):
        build_spec(params=["c=0.5", "afc.c=0.6"])


def test_params_given_as_one_string_is_a_type_error():
    """(Read character by character: "--param needs NAME=VALUES ..., got 'a'" from Python.)"""
    with pytest.raises(TypeError, match="got the string 'afc.c=0.5:0.9:5': pass \\['afc.c=0.5:0.9:5'\\]"):
        build_spec(params="afc.c=0.5:0.9:5")


@pytest.mark.parametrize(("param", "message"), [
    ("afc.cc=1", "--param: unknown parameter 'afc.cc' (did you mean 'afc.c'?)"),
    ("afc.c", "--param needs NAME=VALUES (e.g. afc.c=0.2:1.6:8), got 'afc.c'"),
    ("afc.c=0.1:2", "parameter 'afc.c': bad range '0.1:2' (write start:stop:count, e.g. 0.2:1.6:8)"),
    ("afc.c=1:2:0", "parameter 'afc.c': range '1:2:0' needs a whole count from 1 to 100000, got 0"),
    ("afc.c=1:2:1000001", "parameter 'afc.c': range '1:2:1000001' needs a whole count from 1 to 100000, got 1000001"),  # (1e+06)
    ("afc.c=1:2:2.5", "parameter 'afc.c': range '1:2:2.5' needs a whole count from 1 to 100000, got 2.5"),
    ("afc.c=-1", "parameter 'afc.c': -1.0 is not allowed: afc.c must be a positive finite number, got -1.0"),
    ("afc.c=abc", "parameter 'afc.c': 'abc' is not a number"),
    ("afc.c=nan", "parameter 'afc.c': 'nan' is not a finite number"),
    ("timestep_s=0.001:0.01:3:log2", "parameter 'timestep_s': range spacing must be 'linear' or 'log', got 'log2'"),
    ("integrator=rk5", "parameter 'integrator': 'rk5' is not one of euler, rk4, implicit, implicitfast"),
    ("disturbance=torq", "parameter 'disturbance': 'torq' is not a disturbance "
                         "(use none, torque, spring, harmonic, friction, harmonic_torque, payload, wrench, or kinds joined by '+')"),
    ("afc.feedforward=maybe", "parameter 'afc.feedforward': 'maybe' is not true or false"),
    ("payload_mass_kg=-0.1", "parameter 'payload_mass_kg': -0.1 is not allowed: "
                             "payload mass must be a finite number >= 0, got -0.1"),
])
def test_bad_option_values_name_the_key_and_the_value(param, message):
    with pytest.raises(SweepError) as error:
        build_spec(params=[param])
    assert str(error.value) == message


def test_a_vector_that_does_not_fit_the_arm_names_the_scenario_and_the_joints():
    spec = build_spec(params=["disturbance=torque", "torque.torque_nm=1;2;3"])
    with pytest.raises(SweepError) as error:
        scenarios_of(spec.points())
    assert str(error.value) == ("scenario disturbance=torque, torque.torque_nm=1.0;2.0;3.0: torque.torque_nm needs "
                                "1 or 2 numbers (one per joint of the arm), got 3")


def test_a_parameter_no_scenario_has_is_an_error(tmp_path):
    with pytest.raises(SweepError, match="^parameter 'spring.stiffness_n_per_m' applies only to scenarios with "
                                         "the spring disturbance, and no scenario has it$"):
        build_spec(params=["spring.stiffness_n_per_m=100,200"]).points()
    path = tmp_path / "grid.toml"
    path.write_text('[[grid]]\ndisturbance = "torque"\n"spring.stiffness_n_per_m" = [100, 200]\n'
                    '[[grid]]\ndisturbance = "spring"\n')
    with pytest.raises(SweepError, match="^parameter 'spring.stiffness_n_per_m' applies only to scenarios with "
                                         "the spring disturbance, and no scenario of its grid has it$"):
        load_spec_file(path).points()


def test_bad_combinations_name_their_values():
    with pytest.raises(SweepError, match="^scenario timestep_s=0.01, duration_s=0.001: duration must be at least"):
        scenarios_of(build_spec(params=["timestep_s=0.01", "duration_s=0.001"]).points())


TOML = """
[[grid]]
controller = "afc"
"afc.c" = { start = 0.4, stop = 0.8, count = 3 }
disturbance = ["none", "torque+spring"]
"spring.anchor_m" = [0.2, 0.05]

[[grid]]
controller = "pd"
pd.kd = "2.5,5"

[figures]
heatmap = ["afc.c", "disturbance"]
line = "afc.c"
"""


def test_toml_file_grids_and_figures(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text(TOML)
    spec = load_spec_file(path)
    points = spec.points()
    assert [(p["controller"], p["afc.c"], p["disturbance"]) for p in points[:6]] == [
        ("afc", c, d) for c in (0.4, 0.6, 0.8) for d in ("none", "spring+torque")]
    assert [p["spring.anchor_m"] for p in points[:6]] == [None, [0.2, 0.05]] * 3  # an inner array is one vector (as JSON has it)
    assert [(p["controller"], p["pd.kd"]) for p in points[6:]] == [("pd", 2.5), ("pd", 5.0)]
    assert spec.figures.heatmaps == (("afc.c", "disturbance"),) and spec.figures.lines == ("afc.c",)
    # a --param replaces the key in every grid (and adds it where missing)
    both = build_spec(path, ["duration_s=2", "afc.c=0.5"]).points()
    assert {p["duration_s"] for p in both} == {2.0}
    assert {p["afc.c"] for p in both if p["controller"] == "afc"} == {0.5}


@pytest.mark.parametrize(("text", "message"), [
    ("[grid]\n\"afc.cc\" = 1\n", "[grid] unknown parameter 'afc.cc' (did you mean 'afc.c'?)"),
    ("[grid]\n\"afc.c\" = -1\n",
     "[grid] parameter 'afc.c': -1.0 is not allowed: afc.c must be a positive finite number, got -1.0"),
    ("[grid]\n\"afc.c\" = true\n", "[grid] parameter 'afc.c': true is not a number"),  # TOML's spelling
    ("[grid]\n\"afc.c\" = []\n", "[grid] parameter 'afc.c': empty list"),
    ("[grid]\n\"afc.c\" = { start = 1, stop = 2 }\n",
     "[grid] parameter 'afc.c': a range table needs start, stop, count (and optionally spacing)"),
    ("[grid]\nc = 1\n\"afc.c\" = 2\n", "[grid] parameter 'afc.c' given twice (as 'c' and 'afc.c')"),
    ("[grid]\n\"afc.c\" = 1\nafc.c = 2\n", "[grid] parameter 'afc.c' given twice (as 'afc.c' and 'afc.c')"),
    ("[grids]\n\"afc.c\" = 1\n", "unknown table or key 'grids' (known: grid, figures)"),
    ("", "no [grid] table: nothing to sweep"),
    ("[grid]\n\"afc.c\" = 1\n[figures]\nheatmap = [\"afc.c\"]\n",
     "[figures] heatmap must be a pair of parameter names, got ['afc.c']"),
    ("[grid\n", "not valid TOML: "),
])
def test_toml_errors_name_the_file_the_key_and_the_value(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SweepError) as error:
        load_spec_file(path)
    assert str(error.value).startswith(f"sweep file '{path}': " + message)


# --- batches ------------------------------------------------------------------------------------


def test_plan_groups_by_settings_caps_the_size_and_feeds_every_worker():
    spec = build_spec(params=["afc.c=0.2:1.0:40", "timestep_s=0.001,0.002", SHORT])
    scenarios = scenarios_of(spec.points())
    batches = plan_batches(scenarios, batch_size=16, workers=2)
    assert sorted(i for b in batches for i in b.indices) == list(range(80))
    for batch in batches:
        assert len(batch.indices) <= 16
        assert len({s.simulation for s in batch.scenarios}) == 1
    assert [len(b.indices) for b in batches] == [14, 13, 13, 14, 13, 13]
    assert plan_batches(scenarios, batch_size=16, workers=2) == batches  # deterministic
    # fewer batches than workers: split further, keeping at least 4 arms per batch ...
    assert [len(b.indices) for b in plan_batches(scenarios[:16], workers=4)] == [4, 4, 4, 4]  # 8 at 1 ms, 8 at 2
    assert [len(b.indices) for b in plan_batches(scenarios[:14], workers=4)] == [7, 7]
    # ... and a lone batch only when a second core saves more than starting it takes
    long = scenarios_of(build_spec(params=["afc.c=0.2:1.0:16", "duration_s=100"]).points())
    assert [len(b.indices) for b in plan_batches(long, workers=2)] == [8, 8]
    assert [len(b.indices) for b in plan_batches(long, workers=1)] == [16]
    ten_s = scenarios_of(build_spec(params=["afc.c=0.2:1.0:16", "duration_s=10"]).points())
    assert [len(b.indices) for b in plan_batches(ten_s, workers=2)] == [16]
    assert [len(b.indices) for b in plan_batches(long[:7], workers=2)] == [7]  # parts of 3 arms: too few


# --- payload and the controller's model --------------------------------------------------------


def _afc_inertia(payload: float, model: str) -> np.ndarray:
    scenario = Scenario(controller=AFCGains(model=model), payload_mass_kg=payload,
                        simulation=SimulationSettings(duration_s=0.01))
    return simulate([scenario], keep_traces=True)[0].traces


@pytest.mark.parametrize("payload", [0.0, 0.6])
def test_plant_inertia_model_tracks_the_payload_and_nominal_does_not(payload):
    """IN = c diag(H) from mj_fullM: of the simulated arm (plant), or of the MJCF arm (nominal)."""
    c = AFCGains().c
    for model, variant in (("plant", ArmVariant(payload_mass_kg=payload)), ("nominal", ArmVariant())):
        traces = _afc_inertia(payload, model)
        batch = build_batch([variant], timestep_s=0.001, integrator=INTEGRATORS["rk4"])
        h = DynamicsModel(batch, slice(None)).mass_matrix(traces.q[:1])[0]
        np.testing.assert_allclose(traces.inertia_estimate[0], c * np.diag(h), rtol=1e-14)
    assert not np.allclose(_afc_inertia(payload, "plant").inertia_estimate[0],
                           _afc_inertia(payload, "nominal").inertia_estimate[0])


def test_payload_varies_per_scenario_in_one_batch():
    points = build_spec(params=["payload_mass_kg=0.1,0.3,0.6", "afc.model=nominal", "duration_s=1"]).points()
    results = simulate(scenarios_of(points))
    errors = [r.metrics.mean_error_m for r in results]
    assert len(set(errors)) == 3
    for scenario, result in zip(scenarios_of(points), results, strict=True):
        assert simulate([scenario])[0] == result


# --- faults -------------------------------------------------------------------------------------


def test_unstable_scenarios_are_flagged_and_never_touch_their_neighbours(tmp_path):
    """One batch mixing stable and unstable c: each stable arm gets its solo result, bit for bit."""
    spec = build_spec(params=["afc.c=0.5,1.5,0.8,3.0,0.65", "disturbance=none,torque,harmonic", "duration_s=1"])
    outcome = run_sweep(spec, tmp_path, executor=LocalExecutor(1), batch_size=64, draw=False)
    assert outcome.batches_total == 1 and outcome.complete
    rows = json.loads((tmp_path / "results.json").read_text())["scenarios"]
    scenarios = scenarios_of(spec.points())
    for row, scenario in zip(rows, scenarios, strict=True):
        solo = simulate([scenario])[0]
        assert row["stable"] is solo.stable
        if scenario.controller.c > 1.2:
            assert row["stable"] is False and row["mean_error_m"] is None
            assert 0 < row["diverged_at_s"] < 1.0
        else:
            assert row["stable"] is True and row["diverged_at_s"] is None
            assert row["mean_error_m"] == solo.metrics.mean_error_m
            assert row["max_error_m"] == solo.metrics.max_error_m


# --- a user's controller -----------------------------------------------------------------------

USER_CONTROLLER = '''
from dataclasses import dataclass

from afc_mujoco.controllers.base import CONTROLLERS, Controller
from afc_mujoco.controllers.pd import pd_torque
from afc_mujoco.parameters import Parameters, param


@dataclass(frozen=True, kw_only=True)
class StiffGains(Parameters):
    part = "stiff"
    kp: float = param(700.0, unit="N m/rad", low=0.0, low_open=True, help="position gain")
    kd: float = param(2.5, unit="N m s/rad", low=0.0, low_open=True, help="velocity gain")


@CONTROLLERS.register
class Stiff(Controller):
    """PD under another name, defined outside the package."""

    name = "stiff"
    label = "Stiff"
    color = (0, 0, 0)
    parameters = StiffGains

    def __init__(self, params, context):
        super().__init__(params, context)
        self.kp, self.kd = self.per_joint("kp"), self.per_joint("kd")
        self.current, self.scratch = self.kp * 0.0, self.kp * 0.0

    def currents(self, m, ref):
        pd_torque(m.q, m.qd, ref.q, ref.qd, self.kp, self.kd, self.current, self.scratch)
        self.current /= self.context.kt
        return self.current
'''


WORKER_TIMEOUT_S = 120.0


def _within(seconds, call):
    """call() in a thread: its result, or a failure after `seconds` (a pool whose worker cannot unpickle a
    batch loses it and waits for ever)."""
    box = {}

    def target():
        try:
            box["value"] = call()
        except BaseException as error:  # re-raised in the test's thread
            box["error"] = error

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), f"no result within {seconds} s"
    if "error" in box:
        raise box["error"]
    return box["value"]


def test_a_controller_given_by_file_is_swept_with_its_own_parameters_on_worker_processes(tmp_path, monkeypatch):
    """A user's controller (file.py:Class) and its own `stiff.kp` reach the spawned workers: as PD would."""
    # registered for this test only: every sweep's columns are the parameters of the parts registered
    monkeypatch.setattr(CONTROLLERS, "_parts", dict(CONTROLLERS._parts))
    monkeypatch.setattr(CONTROLLERS, "_references", dict(CONTROLLERS._references))
    path = tmp_path / "stiff_controller.py"
    path.write_text(USER_CONTROLLER)
    spec = build_spec(params=[f"controller={path}:Stiff", "stiff.kp=300,700", "stiff.kd=4", SHORT])
    assert [p["stiff.kp"] for p in spec.points()] == [300.0, 700.0]
    assert all(p["afc.c"] is None and p["pd.kp"] is None for p in spec.points())
    outcome = _within(WORKER_TIMEOUT_S, lambda: run_sweep(spec, tmp_path / "out", executor=LocalExecutor(2),
                                                          batch_size=1, draw=False))
    assert outcome.complete and outcome.batches_run == 2
    rows = json.loads((tmp_path / "out" / "results.json").read_text())["scenarios"]
    assert [r["sweep"]["stiff.kp"] for r in rows] == [300.0, 700.0]
    pd = [r.metrics.mean_error_m for r in simulate(scenarios_of(
        build_spec(params=["controller=pd", "pd.kp=300,700", "pd.kd=4", SHORT]).points()))]
    assert [r["mean_error_m"] for r in rows] == pd and pd[0] != pd[1]
    assert f"{path.resolve()}:Stiff" in CONTROLLERS.loaded_references()


def test_local_workers_hand_back_every_result_and_every_progress_step():
    """Pool workers exit without the interpreter's teardown (`process_exit.exit_at_once`): only after
    multiprocessing has flushed their queues, so no result and no progress step is lost, and the numbers are
    those of the batches run in this process; the progress is never behind the batches handed back."""
    scenarios = scenarios_of(build_spec(params=["afc.c=0.5,0.8,1.5", "disturbance=none,torque,harmonic",
                                                 "duration_s=1.5"]).points())
    batches = plan_batches(scenarios, batch_size=2, workers=2)
    assert len(batches) == 5
    finished: dict[int, list[tuple[object, ...]]] = {}
    steps: list[int] = []

    def outcomes(results):
        return [(r.stable, r.diverged_at_s, r.metrics) for r in results]

    behind: list[int] = []  # per result: arm-steps of the finished batches not yet in the progress

    def keep(batch, results):
        finished[batch.batch_id] = outcomes(results)
        behind.append(sum(b.arm_steps for b in batches if b.batch_id in finished) - sum(steps))

    _within(WORKER_TIMEOUT_S, lambda: LocalExecutor(2).run(batches, keep, steps.append))
    assert finished == {b.batch_id: outcomes(run_batch(b)) for b in batches}
    assert sum(steps) == sum(b.arm_steps for b in batches) and len(steps) >= len(batches)
    assert max(behind) <= 0  # a batch's steps are all in the progress when its results are handed back




def test_a_batch_whose_results_come_before_its_last_progress_steps_counts_them_once():
    """Results and progress come back through different queues: the steps still missing when a batch's
    results arrive are counted then, and the late ones dropped (the bar read '1/3 batches, 0 %' before)."""
    from afc_mujoco.sweep.executors import _BatchSteps

    batch = plan_batches(scenarios_of(build_spec(params=["afc.c=0.5,0.8", SHORT]).points()))[0]
    passed: list[int] = []
    steps = _BatchSteps(passed.append)
    steps.reported((batch.batch_id, 100))
    steps.finished(batch)
    steps.reported((batch.batch_id, batch.arm_steps - 100))  # late: already counted
    assert passed == [100, batch.arm_steps - 100]

UNGUARDED_SCRIPT = """
from pathlib import Path
from afc_mujoco.sweep.executors import LocalExecutor
from afc_mujoco.sweep.run import run_sweep
from afc_mujoco.sweep.spec import build_spec

run_sweep(build_spec(params=["afc.c=0.5,0.8", "duration_s=0.05,0.06"]), Path(__file__).with_name("out"),
          executor=LocalExecutor(2), draw=False)
"""


def test_a_script_without_the_main_guard_gets_an_error_not_a_hang(tmp_path):
    """Each spawned worker re-runs such a script and dies in it: the sweep ends with an error that says why
    (multiprocessing.Pool, used before 2026-12-25, started a new worker for ever)."""
    script = tmp_path / "unguarded.py"
    script.write_text(UNGUARDED_SCRIPT)
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=WORKER_TIMEOUT_S,
                          cwd=tmp_path)
    assert done.returncode != 0
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("afc_mujoco.sweep.executors.SweepWorkerDied: ") and '__name__ == "__main__"' in last
    assert (tmp_path / "out" / "INCOMPLETE").is_file()
    assert json.loads((tmp_path / "out" / "results.json").read_text())["complete"] is False


def test_a_worker_killed_mid_sweep_ends_it_with_an_error_and_keeps_the_finished_batches(tmp_path):
    """SIGKILL to one worker (as the kernel's out-of-memory killer sends it): SweepWorkerDied, the other worker
    is stopped, the finished batches are on disk and --resume finishes the sweep."""
    spec = build_spec(params=["afc.c=0.4:0.8:5", "disturbance=none,torque", "duration_s=2"])
    out = tmp_path / "out"
    box: dict[str, BaseException] = {}

    def sweep():
        try:
            run_sweep(spec, out, executor=LocalExecutor(2), batch_size=1, draw=False)
        except BaseException as error:  # re-raised below, in the test's thread
            box["error"] = error

    thread = threading.Thread(target=sweep, daemon=True)
    thread.start()
    deadline = time.monotonic() + WORKER_TIMEOUT_S
    while not (out / "batches").is_dir() or not list((out / "batches").glob("batch-*.json")):
        assert thread.is_alive() and time.monotonic() < deadline
        time.sleep(0.02)
    workers = multiprocessing.active_children()
    assert len(workers) == 2
    os.kill(workers[0].pid, signal.SIGKILL)
    thread.join(WORKER_TIMEOUT_S)
    assert not thread.is_alive(), "the sweep waits for a dead worker"
    assert isinstance(box.get("error"), SweepWorkerDied) and "resume" in str(box["error"])
    assert not multiprocessing.active_children()
    done = json.loads((out / "results.json").read_text())
    assert done["complete"] is False and 1 <= done["scenarios_done"] < 10
    outcome = run_sweep(spec, out, executor=LocalExecutor(1), batch_size=1, resume=True, draw=False)
    assert outcome.complete and outcome.batches_run == 10 - done["scenarios_done"]

# --- files --------------------------------------------------------------------------------------

GRID = ["afc.c=0.5,0.8,1.5", "disturbance=none,torque", "payload_mass_kg=0.1,0.4", SHORT]


def test_result_files_one_row_per_scenario_with_every_parameter(tmp_path):
    spec = build_spec(params=GRID)
    outcome = run_sweep(spec, tmp_path, executor=LocalExecutor(1), batch_size=5, draw=False)
    assert outcome.complete and outcome.scenarios_total == 12 and outcome.batches_total == 3
    with (tmp_path / "results.csv").open() as file:
        rows = list(csv.DictReader(file))
    assert tuple(rows[0]) == ("index", *parameters(), *METRICS)
    assert [int(r["index"]) for r in rows] == list(range(12))
    assert {r["stable"] for r in rows} == {"true", "false"}
    for row, point in zip(rows, spec.points(), strict=True):
        assert row["afc.c"] == repr(point["afc.c"]) and row["disturbance"] == point["disturbance"]
        assert row["torque.torque_nm"] == ("10.0" if point["disturbance"] == "torque" else "")  # every joint
        assert row["pd.kp"] == "" and row["friction.coulomb_nm"] == ""  # parts not in the sweep: blank
        assert (row["mean_error_m"] == "") is (row["stable"] == "false")
    text = (tmp_path / "results.json").read_text()
    data = json.loads(text)
    assert data["complete"] is True and data["scenarios_total"] == 12
    assert [json.loads(line.strip().rstrip(",")) for line in text.splitlines()
            if line.startswith('    {"index"')] == data["scenarios"]  # one line per scenario
    assert data["swept"] == ["disturbance", "payload_mass_kg", "afc.c"]
    record = data["scenarios"][0]
    assert record["sweep"] == spec.points()[0]
    assert record["parameters"]["gains"]["c"] == 0.5 and record["parameters"]["payload_mass_kg"] == 0.1
    assert {"stable", "diverged_at_s", "mean_error_m", "rms_error_m", "max_error_m"} <= set(record)
    assert not (tmp_path / "INCOMPLETE").exists()
    timings = json.loads((tmp_path / "timings.json").read_text())
    assert timings["arm_steps_run"] == 12 * 300 and timings["wall_time_s"] > 0


def test_files_with_an_item_per_line_read_back_as_written_and_refuse_nan():
    payload = {"format": "f", "none": [], "table": {"a": [1, 2.0, True]}, "rows": [{"a": 1.5, "b": [1, None]}, 2, "s"]}
    text = json_text(payload, item_per_line=True)
    assert json.loads(text) == payload and '    {"a": 1.5, "b": [1, null]},\n' in text
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError):
            json_text({"rows": [{"a": bad}]}, item_per_line=True)


def test_same_sweep_gives_byte_identical_files(tmp_path):
    for name, workers, batch_size in (("a", 1, 5), ("b", 2, 5), ("c", 1, 100)):
        run_sweep(build_spec(params=GRID), tmp_path / name, executor=LocalExecutor(workers),
                  batch_size=batch_size, draw=False)
    for name in ("results.csv", "results.json"):
        reference = (tmp_path / "a" / name).read_bytes()
        assert (tmp_path / "b" / name).read_bytes() == reference
        assert (tmp_path / "c" / name).read_bytes() == reference  # batching does not change a number
        assert b"wall" not in reference


class InterruptAfter:
    """A local executor that raises KeyboardInterrupt (as Ctrl-C does) after `after` batches."""

    name, workers = "local", 1

    def __init__(self, after: int) -> None:
        self.after, self.ran = after, []

    def run(self, batches, on_result, progress=None):
        for batch in batches:
            if len(self.ran) == self.after:
                raise KeyboardInterrupt
            on_result(batch, run_batch(batch))
            self.ran.append(batch.batch_id)


def test_resuming_a_complete_sweep_runs_nothing_and_rewrites_nothing(tmp_path, run_cli):
    """(It rewrote timings.json with 0 arm-steps/s, losing the real timing, and drew figures the sweep had been
    told not to draw.) Figures asked for on the resume are drawn: the way to new figures of a finished sweep."""
    out = tmp_path / "done"
    assert run_cli("sweep", *(a for p in GRID for a in ("-p", p)), "--workers", "1", "--no-figures",
                   "--out", str(out))[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    code, said, _ = run_cli("sweep", "--resume", "--out", str(out))
    assert code == 0 and said.startswith(f"'{out}' holds a complete sweep (12 scenarios, ") and "nothing to run" in said
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before and not (out / "figures").exists()
    pytest.importorskip("matplotlib")
    outcome = run_sweep(None, out, executor=LocalExecutor(1), resume=True, figures=build_spec(lines=["afc.c"]).figures)
    assert outcome.already_complete and outcome.batches_run == 0 and outcome.scenarios_done == 12
    assert [p.name for p in outcome.figures] == ["line_afc.c.png"] and (out / "figures" / "line_afc.c.png").exists()
    assert (out / "timings.json").read_bytes() == before["timings.json"]


def test_the_command_to_finish_an_interrupted_sweep_pastes_whole_into_a_shell(tmp_path):
    """(An --out with a space was printed bare: pasted, the shell split it and the sweep read 'ü' as its file.)"""
    out = tmp_path / "my sweep ü"
    with pytest.raises(SweepInterrupted) as stop:
        run_sweep(build_spec(params=GRID), out, executor=InterruptAfter(1), batch_size=3, draw=False)
    said = str(stop.value).split("finish with: ")[1]
    written = (out / "INCOMPLETE").read_text().split("Finish it with:  ")[1].strip()
    for command in (said, written):
        assert shlex.split(command) == ["afc-mujoco", "sweep", "--resume", "--out", str(out)], command


def test_interrupt_keeps_finished_batches_and_resume_finishes_only_the_rest(tmp_path):
    spec = build_spec(params=GRID)
    run_sweep(spec, tmp_path / "whole", executor=LocalExecutor(1), batch_size=3, draw=False)

    out = tmp_path / "cut"
    first = InterruptAfter(2)
    with pytest.raises(SweepInterrupted) as stop:
        run_sweep(spec, out, executor=first, batch_size=3, draw=False)
    assert stop.value.outcome.scenarios_done == 6 and not stop.value.outcome.complete
    assert "afc-mujoco sweep --resume --out" in (out / "INCOMPLETE").read_text()
    partial = json.loads((out / "results.json").read_text())
    assert partial["complete"] is False and partial["scenarios_done"] == 6
    assert partial["missing_indices"] == list(range(6, 12))
    assert len((out / "results.csv").read_text().splitlines()) == 1 + 6
    with pytest.raises(FolderTaken, match="already holds a sweep .*: add --resume"):
        run_sweep(spec, out, executor=LocalExecutor(1), batch_size=3)

    second = InterruptAfter(99)
    outcome = run_sweep(None, out, executor=second, resume=True, draw=False)
    assert sorted(first.ran + second.ran) == [0, 1, 2, 3] and not set(first.ran) & set(second.ran)
    assert outcome.complete and outcome.batches_run == 2
    assert not (out / "INCOMPLETE").exists()
    for name in ("results.csv", "results.json"):
        assert (out / name).read_bytes() == (tmp_path / "whole" / name).read_bytes()
    # resuming a finished sweep runs nothing; resuming with other parameters is refused
    again = InterruptAfter(99)
    assert run_sweep(spec, out, executor=again, resume=True, draw=False).batches_run == 0 and again.ran == []
    with pytest.raises(SweepError, match="holds a different sweep"):
        run_sweep(build_spec(params=["afc.c=0.3", SHORT]), out, executor=again, resume=True)



def test_resume_of_a_folder_that_is_not_there_or_with_overwrite_is_refused_and_creates_nothing(tmp_path):
    spec = build_spec(params=["afc.c=0.5", SHORT])
    missing = tmp_path / "no" / "such" / "folder"
    with pytest.raises(SweepError, match="there is no such folder"):
        run_sweep(None, missing, executor=LocalExecutor(1), resume=True)
    assert not (tmp_path / "no").exists()
    with pytest.raises(SweepError, match="give one of them"):
        run_sweep(spec, tmp_path / "out", executor=LocalExecutor(1), resume=True, overwrite=True)
    assert not (tmp_path / "out").exists()

def test_ctrl_c_on_the_command_line_then_resume(tmp_path):
    """A real SIGINT to the process group (as a terminal sends it) with two worker processes."""
    out = tmp_path / "sweep"
    code, err = interrupted_sweep(["sweep", "-p", "afc.c=0.4:0.8:5", "-p", "disturbance=none,torque", "-p", "duration_s=2",
                                   "--batch-size", "1", "--workers", "2", "--no-figures"], out, batches=2)
    assert code == 130, err
    assert "interrupted:" in err and "--resume" in err
    done = json.loads((out / "results.json").read_text())
    assert done["complete"] is False and 2 <= done["scenarios_done"] < 10
    resumed = subprocess.run([sys.executable, "-m", "afc_mujoco", "sweep", "--resume", "--out", str(out),
                              "--no-figures", "--workers", "1"], capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    whole = tmp_path / "whole"
    run_sweep(build_spec(params=["afc.c=0.4:0.8:5", "disturbance=none,torque", "duration_s=2"]), whole,
              executor=LocalExecutor(1), batch_size=1, draw=False)
    for name in ("results.csv", "results.json"):
        assert (out / name).read_bytes() == (whole / name).read_bytes()


# --- figures and the command line ---------------------------------------------------------------




def test_sweep_command_writes_results_and_figures(run_cli, tmp_path):
    pytest.importorskip("matplotlib")
    code, out, err = run_cli("sweep", "-p", "afc.c=0.5,0.8,1.5", "-p", "timestep_s=0.001,0.002",
                            "-p", "disturbance=none,spring", "-p", SHORT, "--heatmap", "afc.c,timestep_s",
                            "--line", "afc.c", "--workers", "1", "--out", str(tmp_path))
    assert code == 0, err
    assert "12 scenarios" in out and "stable" in out
    assert "sweep: 12 of 12 scenarios to run" in err  # plain progress when not a terminal
    for name in ("heatmap_afc.c_timestep_s.png", "line_afc.c.png"):
        assert (tmp_path / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sweep_command_bad_input_is_one_line_and_exit_2(run_cli, tmp_path):
    code, out, err = run_cli("sweep", "-p", "afc.c=0", "--out", str(tmp_path))
    assert code == 2
    assert err == ("afc-mujoco: error: parameter 'afc.c': 0.0 is not allowed: afc.c must be a positive finite number, "
                   "got 0.0\n")
    path = tmp_path / "bad.toml"
    path.write_text("[grid]\nintegrator = 'rk5'\n")
    code, _, err = run_cli("sweep", str(path), "--out", str(tmp_path))
    assert code == 2 and err.count("\n") == 1 and "'rk5' is not one of" in err
    assert not (tmp_path / "results.csv").exists()
    code, _, err = run_cli("sweep", "--out", str(tmp_path))
    assert code == 2 and err == ("afc-mujoco: error: nothing to sweep: give a TOML file and/or -p NAME=VALUES "
                                 "(see --list-parameters)\n")
    code, _, err = run_cli("sweep", "--resume", "--out", str(tmp_path / "none"))
    assert code == 2 and "no sweep to resume in" in err


def test_sweep_command_lists_parameters(run_cli):
    code, out, _ = run_cli("sweep", "--list-parameters")
    assert code == 0
    for name in parameters():
        assert name in out


def test_figures_of_parameters_not_swept_are_refused_before_the_sweep_runs_unless_not_drawn(tmp_path):
    spec = build_spec(params=["afc.c=0.5,0.8", SHORT], heatmaps=["afc.c,timestep_s"])
    with pytest.raises(SweepError, match="heat map: 'timestep_s' is not swept \\(swept: afc.c\\)"):
        run_sweep(spec, tmp_path / "a", executor=LocalExecutor(1))
    assert not (tmp_path / "a").exists()
    assert run_sweep(spec, tmp_path / "b", executor=LocalExecutor(1), draw=False).complete
    with pytest.raises(SweepError, match="'timestep_s' is not swept"):  # nor on a resume that draws
        run_sweep(None, tmp_path / "b", executor=LocalExecutor(1), resume=True)


def test_batch_objects_report_their_arm_steps():
    spec = build_spec(params=["afc.c=0.5,0.8", "duration_s=0.5"])
    scenarios = scenarios_of(spec.points())
    assert Batch(0, (0, 1), tuple(scenarios)).arm_steps == 1000


@pytest.mark.parametrize(("option", "message"), [
    ("duration_s=0", "parameter 'duration_s': 0.0 is not allowed: simulation.duration_s must be a positive finite "
                     "number, got 0.0"),
    ("timestep_s=0", "parameter 'timestep_s': 0.0 is not allowed: simulation.timestep_s must be a positive finite "
                     "number, got 0.0"),
])
def test_step_and_duration_errors_name_their_own_parameter(option, message):
    from afc_mujoco.sweep.spec import parse_param_option

    with pytest.raises(SweepError) as error:
        parse_param_option(option)
    assert str(error.value).startswith(message)


def test_the_compiled_engine_insisted_on_refuses_a_controller_without_a_compiled_form_before_writing(
        tmp_path, monkeypatch):
    pytest.importorskip("numba")
    monkeypatch.setenv("AFC_MUJOCO_ENGINE", "compiled")
    plain = str(Path(__file__).parent.parent / "benchmarks" / "examples" / "critical_pd.py") + ":CriticalPD"
    compiled = plain.replace("critical_pd.py:CriticalPD", "critical_pd_compiled.py:CriticalPDCompiled")
    spec = build_spec(params=[f"controller={plain},{compiled},afc", "duration_s=0.05"])
    with pytest.raises(SweepError, match="the compiled engine cannot run the controller 'critical_pd': no compiled "
                                         "form .*; --engine auto runs it on the numpy path"):
        run_sweep(spec, tmp_path / "out", executor=LocalExecutor(1), draw=False)
    assert not (tmp_path / "out").exists()
    assert CONTROLLERS.get(compiled).has_compiled_form() and CONTROLLERS.get("afc").has_compiled_form()
    assert not CONTROLLERS.get(plain).has_compiled_form()


KICK = """
from dataclasses import dataclass

from afc_mujoco.disturbances.base import Applier, Disturbance
from afc_mujoco.parameters import param


class KickApplier(Applier):
    per_step = True  # and no compiled form

    def before_step(self, k, t):
        self.batch.reshape(self.data.qfrc_applied)[self.has] = 1.0 if t < 0.01 else 0.0


@dataclass(frozen=True, kw_only=True)
class Kick(Disturbance):
    name = "kick"
    label = "a kick"
    controller_sees = "nothing"
    applier = KickApplier
    size_nm: float = param(1.0, unit="N m", help="kick")
"""


def test_the_compiled_engine_insisted_on_refuses_a_disturbance_without_a_compiled_form_before_writing(
        tmp_path, monkeypatch):
    from afc_mujoco.disturbances import DISTURBANCES

    pytest.importorskip("numba")
    (tmp_path / "kick.py").write_text(KICK)
    kick = DISTURBANCES.get(f"{tmp_path / 'kick.py'}:Kick")
    assert not kick.applier.has_compiled_form()
    assert all(kind.applier.has_compiled_form() for kind in DISTURBANCES if kind.applier and kind is not kick)
    spec = build_spec(params=["disturbance=torque,kick", "duration_s=0.05"])
    monkeypatch.setenv("AFC_MUJOCO_ENGINE", "compiled")
    with pytest.raises(SweepError, match="the compiled engine cannot run the disturbance 'kick': an applier that "
                                         "acts every step without a compiled form .*; --engine auto runs it on the "
                                         "numpy path"):
        run_sweep(spec, tmp_path / "out", executor=LocalExecutor(1), draw=False)
    assert not (tmp_path / "out").exists()
    monkeypatch.setenv("AFC_MUJOCO_ENGINE", "auto")
    outcome = run_sweep(spec, tmp_path / "out", executor=LocalExecutor(1), draw=False)
    assert outcome.complete and outcome.scenarios_stable == 2


class _Messages:
    """A progress queue holding these messages (get_nowait as multiprocessing's queue)."""

    def __init__(self, messages):
        self.messages = list(messages)

    def get_nowait(self):
        import queue

        if not self.messages:
            raise queue.Empty
        return self.messages.pop(0)


def test_a_workers_note_that_it_compiles_is_told_by_the_parent_once(monkeypatch):
    """Workers send their `loop.tell_compiling` notes through the progress queue (a worker's own line would break
    the parent's progress bar); the parent tells each note once, however many workers compile, and passes the
    steps on."""
    from afc_mujoco.kernel import loop
    from afc_mujoco.sweep import executors

    told, advanced = [], []
    monkeypatch.setattr(loop, "tell_compiling", told.append)
    steps = executors._BatchSteps(advanced.append)
    executors._drain(_Messages([("steps", (0, 5)), ("compiling", "note"), ("steps", (1, 2)), ("compiling", "note"),
                                ("compiling", "other")]), steps)
    assert advanced == [5, 2] and told == ["note", "other"]
    sent = []
    monkeypatch.setattr(executors, "_progress_queue", type("Queue", (), {"put": lambda self, m: sent.append(m)})())
    executors._tell_parent("note")
    assert sent == [("compiling", "note")]


def test_compiling_time_is_reported_apart_the_longest_of_any_one_process(tmp_path, run_cli, monkeypatch):
    """A sweep's timings.json and its last line give what compiling took (the longest of any one process: the
    workers compile at the same time) and leave it out of the arm-steps per second; an executor that does not
    say gives null."""
    from afc_mujoco.kernel import loop
    from afc_mujoco.sweep import executors

    times = executors._CompileTimes()
    for process, seconds in (("host:1", 1.0), ("host:2", 2.5), ("host:1", 2.0)):
        assert times.add(executors._Ran(["r"], seconds, process)) == ["r"]
    assert times.longest_s == 3.0

    real_run_batch = executors.run_batch

    def compiling_batch(batch, progress=None):  # as if the batch's loop compiled for 1 ms here
        loop._compiled_s[0] += 0.001
        return real_run_batch(batch, progress)

    monkeypatch.setattr(executors, "run_batch", compiling_batch)
    before = loop.compile_time_s()  # (more than 2 ms later where the loop's machine code is not cached yet)
    code, out, err = run_cli("sweep", "--workers", "1", "--batch-size", "6", "--no-figures", "--out",
                             str(tmp_path / "sweep"), *(f"-p{p}" for p in GRID))
    assert code == 0, err
    timings = json.loads((tmp_path / "sweep" / "timings.json").read_text())
    assert timings["compile_s"] == pytest.approx(loop.compile_time_s() - before) and timings["compile_s"] > 0.0019  # (float sums)
    assert timings["arm_steps_per_s"] == timings["arm_steps_run"] / (timings["wall_time_s"] - timings["compile_s"])
    assert "ran 2 of 2 batches in" in out and "s of it compiling the loop, once" in out

    run_sweep(build_spec(params=GRID), tmp_path / "other", executor=InterruptAfter(100), draw=False)
    assert json.loads((tmp_path / "other" / "timings.json").read_text())["compile_s"] is None


class FailAfter(InterruptAfter):
    """A local executor whose batch `after` fails, as a user's part that raises does."""

    def run(self, batches, on_result, progress=None):
        from afc_mujoco.errors import AfcMujocoError

        try:
            super().run(batches, on_result, progress)
        except KeyboardInterrupt:
            raise AfcMujocoError("the controller 'x' failed") from None


def test_a_new_sweep_that_fails_before_any_batch_finished_leaves_nothing(tmp_path):
    """(It left plan.json, an INCOMPLETE saying --resume, and results files of no scenario.) A folder of the user's
    keeps its own files; once a batch has finished, the sweep is kept for --resume."""
    from afc_mujoco.errors import AfcMujocoError

    spec = build_spec(params=GRID)
    with pytest.raises(AfcMujocoError, match="the controller 'x' failed"):
        run_sweep(spec, tmp_path / "new", executor=FailAfter(0), batch_size=3, draw=False)
    assert not (tmp_path / "new").exists()
    (tmp_path / "own").mkdir()
    (tmp_path / "own" / "notes.txt").write_text("mine")
    with pytest.raises(AfcMujocoError):
        run_sweep(spec, tmp_path / "own", executor=FailAfter(0), batch_size=3, draw=False)
    assert [p.name for p in (tmp_path / "own").iterdir()] == ["notes.txt"]
    with pytest.raises(AfcMujocoError):
        run_sweep(spec, tmp_path / "kept", executor=FailAfter(1), batch_size=3, draw=False)
    assert (tmp_path / "kept" / "INCOMPLETE").is_file() and len(list((tmp_path / "kept" / "batches").iterdir())) == 1
    outcome = run_sweep(None, tmp_path / "kept", executor=LocalExecutor(1), resume=True, draw=False)
    assert outcome.complete and outcome.batches_run == 3
