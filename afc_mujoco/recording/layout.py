"""The recording's default layout (a rerun blueprint stored in the file)."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from typing import Any

from afc_mujoco.paper.table import DISTURBANCE_CASES
from afc_mujoco.recording.entities import REFERENCE, TIMELINE, case_path
from afc_mujoco.sim.scenario import Scenario

# --- the layout ------------------------------------------------------------------------------------

def blueprint(scenarios: Sequence[Scenario]) -> Any:
    """The default layout: tabs of grids, one column per disturbance, AFC and PD overlaid in each view.

    Tab 1 mirrors the paper's Figs. 6-13: the path in the plane (top row) and the track error
    (bottom row) per disturbance. Tab 2: AFC's −Td* over the true Td, and IN over diag(H). Then a
    tab per disturbance with joint angles, joint errors, motor currents and joint torques (AFC and
    PD in each view), and one with every case's parameters and metrics.
    """
    import rerun.blueprint as rrb

    columns = _disturbance_columns(scenarios)
    by_column: dict[str, list[Scenario]] = defaultdict(list)
    for s in scenarios:
        by_column[case_path(s).rsplit("/", 1)[1]].append(s)
    bounds = rrb.VisualBounds2D(x_range=[-0.02, 0.4], y_range=[-0.26, 0.03])  # y flipped by /plane
    paths, errors = [], []
    for d in columns:
        roots = [case_path(s) for s in by_column[d]]
        paths.append(rrb.Spatial2DView(name=f"path: {d}", origin="/", visual_bounds=bounds,
                                       contents=[f"{REFERENCE}/plane/**", *(f"{r}/plane/**" for r in roots)]))
        errors.append(rrb.TimeSeriesView(name=f"track error [mm]: {d}", origin="/",
                                         contents=[f"{r}/track_error_mm" for r in roots]))
    tabs: list[Any] = [rrb.Grid(*paths, *errors, grid_columns=len(columns), name="Paper: path and track error")]
    estimating = [(d, [case_path(s) for s in by_column[d]
                       if "disturbance_estimate_nm" in s.controller_class.signals_exposed]) for d in columns]
    afc = [(d, roots) for d, roots in estimating if roots]
    if afc:
        estimates = [rrb.TimeSeriesView(name=f"−Td* vs Td [N m]: {d}", origin="/",
                                        contents=[f"{r}/disturbance/**" for r in roots]) for d, roots in afc]
        inertias = [rrb.TimeSeriesView(name=f"IN vs diag(H) [kg m²]: {d}", origin="/",
                                       contents=[f"{r}/inertia/**" for r in roots]) for d, roots in afc]
        tabs.append(rrb.Grid(*estimates, *inertias, grid_columns=len(afc), name="Estimates vs truth"))
    signals = (("joints/angle_rad", "joint angles [rad]"), ("joints/error_rad", "joint errors [rad]"),
               ("joints/current_a", "motor currents [A]"), ("joints/torque_nm", "joint torques [N m]"))
    for d in columns:
        roots = [case_path(s) for s in by_column[d]]
        views = [rrb.TimeSeriesView(name=f"{label}: {d}", origin="/",
                                    contents=[f"{r}/{entity}" for r in roots]
                                    + ([f"{REFERENCE}/joints/angle_rad"] if entity == "joints/angle_rad" else []))
                 for entity, label in signals]
        tabs.append(rrb.Grid(*views, grid_columns=2, name=f"Joints: {d}"))
    docs = [rrb.TextDocumentView(name=case_path(s), origin=f"{case_path(s)}/info") for s in scenarios]
    tabs.append(rrb.Grid(*docs, grid_columns=max(1, len(columns)), name="Parameters and metrics"))
    return rrb.Blueprint(
        rrb.Tabs(*tabs, active_tab=0),
        rrb.TimePanel(timeline=TIMELINE, state="expanded"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        auto_views=False,
    )


def _disturbance_columns(scenarios: Sequence[Scenario]) -> list[str]:
    """Disturbance segments in the paper's order first, then any others in order of appearance."""
    seen = list(dict.fromkeys(case_path(s).rsplit("/", 1)[1] for s in scenarios))
    return [d for d in DISTURBANCE_CASES if d in seen] + [d for d in seen if d not in DISTURBANCE_CASES]


