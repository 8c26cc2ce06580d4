"""Where and why our Table 1 differs from the paper's: the same eight cases under variants.

Prints a Markdown table of mean track error [mm] for AFC and PD under the paper's four cases,
at bench's defaults and with one setting changed at a time, and the AFC stability limits on c
that the linearised discrete loop predicts (afc_mujoco.sim.analysis). README.md quotes its output.

    python benchmarks/paper_differences.py
"""

from __future__ import annotations

from afc_mujoco.arms.path import CirclePath
from afc_mujoco.controllers import AFCGains, PDGains
from afc_mujoco.paper.table import DISTURBANCE_CASES, PAPER_DISTURBANCES, TABLE_1_MEAN_ERROR_M
from afc_mujoco.sim.analysis import c_bound_along_path, critical_c, path_inertia
from afc_mujoco.sim.scenario import Scenario, SimulationSettings
from afc_mujoco.sim.simulation import simulate

VARIANTS: list[tuple[str, AFCGains | PDGains, SimulationSettings]] = [
    ("AFC, bench defaults (c = 0.8)", AFCGains(), SimulationSettings()),
    *[(f"AFC, c = {c}", AFCGains(c=c), SimulationSettings()) for c in (0.4, 0.6, 1.0, 1.1, 1.2)],
    ("AFC, with feed-forward", AFCGains(feedforward=True), SimulationSettings()),
    ("AFC, timestep 0.5 ms", AFCGains(), SimulationSettings(timestep_s=0.0005)),
    ("AFC, timestep 2 ms", AFCGains(), SimulationSettings(timestep_s=0.002)),
    ("AFC, Euler integrator", AFCGains(), SimulationSettings(integrator="euler")),
    ("PD, bench defaults", PDGains(), SimulationSettings()),
    ("PD, timestep 0.5 ms", PDGains(), SimulationSettings(timestep_s=0.0005)),
    ("PD, Kd = 10", PDGains(kd=10.0), SimulationSettings()),
    ("PD, Kd = 25", PDGains(kd=25.0), SimulationSettings()),
]


def cell(result_metrics: object) -> str:
    return f"{result_metrics.mean_error_m * 1e3:.3f}" if result_metrics else "unstable"  # type: ignore[attr-defined]


def main() -> None:
    print("| variant | " + " | ".join(DISTURBANCE_CASES) + " |")
    print("|---|" + "---:|" * len(DISTURBANCE_CASES))
    for controller in ("afc", "pd"):
        paper = [f"{TABLE_1_MEAN_ERROR_M[(controller, case)] * 1e3:.3f}" for case in DISTURBANCE_CASES]
        print(f"| paper, {controller.upper()} | " + " | ".join(paper) + " |")
    for label, gains, settings in VARIANTS:
        scenarios = [Scenario(controller=gains, disturbances=PAPER_DISTURBANCES[case], simulation=settings)
                     for case in DISTURBANCE_CASES]
        print(f"| {label} | " + " | ".join(cell(r.metrics) for r in simulate(scenarios)) + " |")
    print("\nAFC stability limit on c along the path (afc_mujoco.sim.analysis; Kp = 750, Kd = 500, Kc = 1):")
    print("| payload (kg) | inner loop alone: min 2/λmax(diag(H)H⁻¹) | critical c, 0.5 ms | 1 ms | 2 ms |")
    print("|---:|---:|---:|---:|---:|")
    for payload in (0.0, 0.1, 0.5, 1.0):
        inertias = path_inertia(CirclePath(), payload_mass_kg=payload)
        inner = c_bound_along_path(CirclePath(), payload_mass_kg=payload).min()
        limits = [critical_c(inertias, AFCGains(), step, tolerance=1e-3) for step in (0.0005, 0.001, 0.002)]
        print(f"| {payload} | {inner:.3f} | " + " | ".join(f"{c:.3f}" for c in limits) + " |")


if __name__ == "__main__":
    main()
