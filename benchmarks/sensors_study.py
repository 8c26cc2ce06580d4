"""Does AFC survive real sensors? The runs behind the README section of that name.

Prints Markdown tables (mean track error [mm] of 10 s runs, 1 ms control, RK4; "lost at t" where
a run broke the stability rule):

1. the `lab` preset taken apart: ideal sensors plus one of its ingredients at a time, then all of
   them, AFC at c = 0.8, with the critical c of the linearised loop where the ingredient is linear;
2. the measurement delay against c: the linearised loop's critical c and the largest c of a
   0.05 grid at which full runs under the constant torque and the harmonic force stay stable;
3. what it takes: the `lab` chain mended one usual fix at a time (`MENDS`, chosen after the
   preset failed, and said so);
4. the acceleration estimators in the mended chain, each at c = 0.2 … 1.6, scored by the worst of
   the four paper cases; the best is the one with the smallest score;
5. Table 1 re-measured for every controller: ideal, `lab` as chosen, and the mended chain with the
   best estimator of 4, beside the paper's numbers.

    python benchmarks/sensors_study.py            # about a minute on two cores

The preset, the grids and the scoring rule were chosen before the runs; the mends of section 3 after
the preset failed.
"""

from __future__ import annotations

import dataclasses

from afc_mujoco.arms.path import CirclePath
from afc_mujoco.controllers import CONTROLLERS, AFCGains
from afc_mujoco.paper.bench import field_scenarios
from afc_mujoco.paper.table import DISTURBANCE_CASES, TABLE_1_MEAN_ERROR_M
from afc_mujoco.sensors.settings import PRESETS
from afc_mujoco.sim.analysis import LoopSensors, critical_c, path_inertia
from afc_mujoco.sim.simulation import ScenarioResult, simulate
from afc_mujoco.sweep.parameters import format_value

CASES = ",".join(DISTURBANCE_CASES)
LAB_SENSORS, LAB_ACTUATOR = PRESETS["lab"]
LAB = ["sensors=lab"]  # the preset; settings given beside it replace the preset's


def cell(result: ScenarioResult) -> str:
    """Mean error [mm], or where the run was lost."""
    if result.metrics is None:
        return f"lost at {result.diverged_at_s:.2f} s"
    return f"{result.metrics.mean_error_m * 1e3:.3f}"


def worst(results: list[ScenarioResult]) -> float:
    """The largest mean error [m] of a set of runs; infinite if one was lost."""
    return max(r.metrics.mean_error_m if r.metrics else float("inf") for r in results)


# The mends of section 3, in order (chosen after the lab preset failed, each a designer's usual fix).
MENDS: list[tuple[str, list[str]]] = [
    ("lab", []),
    ("+ the torque filtered as the acceleration (matched)", ["sensors.matched_filter=true"]),
    ("+ a tachometer instead of differenced angles", ["sensors.velocity=tachometer"]),
    ("+ Kt calibrated (kt_error = 0)", ["actuator.kt_error=0"]),
    ("+ the torque sensor zeroed (bias = 0)", ["sensors.torque_bias_nm=0"]),
]


def ingredients() -> list[tuple[str, list[str]]]:
    """The lab preset's settings that differ from the ideal one, one by one."""
    ideal_sensors, ideal_actuator = PRESETS["ideal"]
    found = []
    for prefix, lab, ideal in (("sensors", LAB_SENSORS, ideal_sensors), ("actuator", LAB_ACTUATOR, ideal_actuator)):
        for name, value in lab.values().items():
            if value != getattr(ideal, name):
                found.append((f"{prefix}.{name} = {format_value(value)}", [f"{prefix}.{name}={format_value(value)}"]))
    # the acceleration low-pass needs its order and cutoff with it
    return [(label, params + (["sensors.acceleration_order=2", "sensors.acceleration_cutoff_hz=100.0"]
                              if "acceleration=" in label else [])) for label, params in found]


def main() -> None:
    inertias = path_inertia(CirclePath(), samples=120)
    afc = AFCGains()
    print("## 1. The lab preset taken apart (AFC, c = 0.8)\n")
    print("| chain | " + " | ".join(DISTURBANCE_CASES) + " | critical c (linearised loop) |")
    print("|---|" + "---:|" * (len(DISTURBANCE_CASES) + 1))
    rows = [("ideal", []), *ingredients(), ("lab (all of the above)", LAB)]
    for label, params in rows:
        results = simulate(field_scenarios("afc", CASES, params))
        sensors = results[0].scenario.sensors
        linear = dataclasses.replace(sensors, angle="exact", torque_noise_nm=0.0, torque_bias_nm=0.0)
        c_star = critical_c(inertias, afc, 0.001, tolerance=1e-3, sensors=LoopSensors.of(linear))
        print(f"| {label} | " + " | ".join(cell(r) for r in results) + f" | {c_star:.3f} |")

    print("\n## 2. Measurement delay against c (AFC, ideal otherwise)\n")
    print("| delay [periods] | critical c, linearised loop | largest stable c, torque | largest stable c, harmonic |")
    print("|---:|---:|---:|---:|")
    grid = [round(0.05 * i, 2) for i in range(1, 25)]
    for delay in range(6):
        c_star = critical_c(inertias, afc, 0.001, tolerance=1e-3, sensors=LoopSensors(delay_periods=delay))
        results = simulate(field_scenarios("afc", "torque,harmonic", [f"sensors.delay_periods={delay}",
                                                                       "afc.c=" + ",".join(map(str, grid))]))
        stable = {case: max((r.scenario.controller.c for r in results  # type: ignore[attr-defined]
                             if r.stable and r.scenario.disturbance_name == case), default=None)
                  for case in ("torque", "harmonic")}
        shown = {k: "none" if v is None else f"{v:.2f}" for k, v in stable.items()}
        print(f"| {delay} | {c_star:.3f} | {shown['torque']} | {shown['harmonic']} |")

    print("\n## 3. What it takes: the lab chain, mended one step at a time (AFC)\n")
    print("| chain | c | " + " | ".join(DISTURBANCE_CASES) + " | critical c |")
    print("|---|---:|" + "---:|" * (len(DISTURBANCE_CASES) + 1))
    mended: list[str] = [*LAB]
    for label, fix in MENDS:
        mended = [*mended, *fix]
        for c in (0.8, 0.5):
            results = simulate(field_scenarios("afc", CASES, [*mended, f"afc.c={c}"]))
            linear = dataclasses.replace(results[0].scenario.sensors, angle="exact", torque_noise_nm=0.0,
                                         torque_bias_nm=0.0)
            c_star = critical_c(inertias, afc, 0.001, tolerance=1e-3, sensors=LoopSensors.of(linear))
            print(f"| {label} | {c} | " + " | ".join(cell(r) for r in results) + f" | {c_star:.3f} |")

    print("\n## 4. Acceleration estimators in the mended chain (AFC; worst of the four cases, mm)\n")
    estimators = [("difference", ["sensors.acceleration=difference"])]
    for cutoff in (25, 50, 100, 200):
        estimators.append((f"low-pass, 2nd order, {cutoff} Hz, matched",
                           ["sensors.acceleration=lowpass", f"sensors.acceleration_cutoff_hz={cutoff}"]))
    for bandwidth in (25, 50, 100, 200):
        estimators.append((f"α-β-γ observer, {bandwidth} Hz", ["sensors.acceleration=observer",
                                                                f"sensors.observer_bandwidth_hz={bandwidth}"]))
    cs = (0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.6)
    print("| estimator | " + " | ".join(f"c = {c}" for c in cs) + " |")
    print("|---|" + "---:|" * len(cs))
    best: tuple[float, str, list[str], float] = (float("inf"), "", [], 0.8)
    for label, params in estimators:
        scores = []
        for c in cs:
            results = simulate(field_scenarios("afc", CASES, [*mended, *params, f"afc.c={c}"]))
            scores.append(worst(results))
            if scores[-1] < best[0]:
                best = (scores[-1], label, params, c)
        print(f"| {label} | " + " | ".join("lost" if s == float("inf") else f"{s * 1e3:.3f}" for s in scores) + " |")
    print(f"\nbest: {best[1]} at c = {best[3]} (worst case {best[0] * 1e3:.3f} mm)")

    print("\n## 5. Table 1 re-measured: ideal, lab as chosen, the mended chain with the best estimator\n")
    print("| controller | chain | " + " | ".join(DISTURBANCE_CASES) + " |")
    print("|---|---|" + "---:|" * len(DISTURBANCE_CASES))
    for controller in ("afc", "pd"):
        paper = [f"{TABLE_1_MEAN_ERROR_M[(controller, case)] * 1e3:.3f}" for case in DISTURBANCE_CASES]
        print(f"| {controller} | paper | " + " | ".join(paper) + " |")
    chains = [("ideal", []), ("lab", LAB), (f"mended, {best[1]}", [*mended, *best[2]])]
    for name in CONTROLLERS.names():
        for chain, params in chains:
            extra = [f"afc.c={best[3]}"] if name == "afc" and chain.startswith("mended") else []
            results = simulate(field_scenarios(name, CASES, [*params, *extra]))
            label = chain + (f", c = {best[3]}" if extra else "")
            print(f"| {name} | {label} | " + " | ".join(cell(r) for r in results) + " |")


if __name__ == "__main__":
    main()
