"""Figures of a sweep, drawn from its results.json: heat maps over two parameters, line plots over one.

- Heat map (X, Y): mean track error [mm] on a log colour scale, one cell per (X, Y) pair; cells
  whose scenario was unstable are grey and cross-hatched, cells with no scenario are blank. One
  panel per combination of the other swept parameters (e.g. one per disturbance).
- Line plot (X): mean track error [mm] against X, log scale, one line per combination of the
  other swept parameters (e.g. per controller and disturbance); an unstable scenario breaks its
  line and is marked with a cross, in the line's colour, in a strip labelled "unstable" above.

A figure draws the scenarios its parameters apply to: a heat map of `afc.c` cannot show PD,
whose scenarios have no c. What it leaves out is said in the figure's title and in the notes
`draw_sweep_figures` returns (printed by the command), with the figure that would show it when
there is one (`tdc.c` for TDC's c).

With no figure asked for, a sweep draws a heat map of its first two numeric swept parameters that
some scenario has both of (or a line plot of the first), then one more for each swept controller that figure leaves
out, over the numeric swept parameters that apply to that controller. Needs matplotlib, the
optional extra `plot`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from afc_mujoco.results import prepare_output_dir, write_atomic
from afc_mujoco.sweep.parameters import format_value, parameters, varying
from afc_mujoco.sweep.spec import FigureSpec

MAX_PANELS = 16
MAX_LINES = 12


class FigureError(Exception):
    """A figure cannot be drawn (matplotlib missing, or the parameters do not make one)."""


def _figure_class() -> Any:
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise FigureError("figures need matplotlib: pip install 'afc-mujoco[plot]'") from None
    return Figure


def load_rows(results_json: Path) -> tuple[list[dict[str, Any]], list[str]]:
    """(rows, swept parameter names) of a sweep's results.json; a row is a scenario's parameters
    plus stable and mean_error_m."""
    data = json.loads(Path(results_json).read_text(encoding="utf-8"))
    rows = [{**_hashable(r["sweep"]), "stable": r["stable"], "mean_error_m": r["mean_error_m"]}
            for r in data["scenarios"]]
    return rows, list(data["swept"])


def _hashable(point: dict[str, Any]) -> dict[str, Any]:
    """A scenario's parameters with vectors (lists in JSON) as tuples: values that panels, lines and axes can
    be keyed on."""
    return {name: tuple(value) if isinstance(value, list) else value for name, value in point.items()}


@dataclass(frozen=True)
class SweepFigures:
    """The figures drawn, and notes: what a figure leaves out, why one could not be drawn."""

    paths: list[Path]
    notes: list[str]


def _figure_of(rows: Sequence[dict[str, Any]], names: Sequence[str]) -> FigureSpec:
    """A heat map of the first two names that some row has both of, else a line plot of the first, or nothing."""
    for i, x in enumerate(names):
        for y in names[i + 1:]:
            if _shows(rows, (x, y)):
                return FigureSpec(heatmaps=((x, y),))
    return FigureSpec(lines=(names[0],)) if names else FigureSpec()


def _axes(spec: FigureSpec) -> list[tuple[str, ...]]:
    return [*spec.heatmaps, *((x,) for x in spec.lines)]


def _shows(rows: Sequence[dict[str, Any]], axes: Sequence[str]) -> list[dict[str, Any]]:
    """The rows a figure over these parameters draws: those all of them apply to."""
    return [r for r in rows if all(r.get(a) is not None for a in axes)]


def _controllers(rows: Sequence[dict[str, Any]]) -> list[str]:
    return list(dict.fromkeys(str(r.get("controller")) for r in rows))


def default_figures(rows: Sequence[dict[str, Any]], swept: Sequence[str]) -> FigureSpec:
    """The figure of the first two numeric swept parameters that apply together, then one per controller that
    it leaves out."""
    numeric = [name for name in swept if parameters()[name].numeric]
    chosen = _axes(_figure_of(rows, numeric))
    for controller in _controllers(rows):
        own = [r for r in rows if str(r.get("controller")) == controller]
        if any(_shows(own, axes) for axes in chosen):
            continue
        applying = [n for n in numeric if any(r.get(n) is not None for r in own)]
        extra = _axes(_figure_of(own, applying))
        chosen += [axes for axes in extra if axes not in chosen]
    return FigureSpec(heatmaps=tuple(a for a in chosen if len(a) == 2),  # type: ignore[misc]
                      lines=tuple(a[0] for a in chosen if len(a) == 1))


def left_out(rows: Sequence[dict[str, Any]], axes: Sequence[str]) -> str | None:
    """What a figure over these parameters leaves out, by controller, e.g. '4 scenarios of pd (afc.c
    does not apply to them; see tdc.c)'; None if it shows every row."""
    missing = [r for r in rows if any(r.get(a) is None for a in axes)]
    if not missing:
        return None
    parts = []
    for controller in _controllers(missing):
        own = [r for r in missing if str(r.get("controller")) == controller]
        absent = [a for a in axes if any(r.get(a) is None for r in own)]
        instead = [f"{controller}.{a.split('.', 1)[1]}" for a in absent if "." in a]
        instead = [n for n in instead if any(r.get(n) is not None for r in own)]
        see = f"; see {', '.join(instead)}" if instead else ""
        count = f"{len(own)} scenario{'s' if len(own) != 1 else ''}"
        parts.append(f"{count} of {controller} ({', '.join(absent)} does not apply to "
                     f"{'them' if len(own) != 1 else 'it'}{see})")
    return "; ".join(parts)


def draw_sweep_figures(results_json: Path, spec: FigureSpec, out_dir: Path) -> SweepFigures:
    """Draw the figures of spec (or the default ones) from results.json into out_dir.

    A figure that cannot be drawn (too many panels, a parameter not swept) is a note, not an
    error (`run_sweep` refuses such figures before it runs: `check_figures`); matplotlib missing is a
    FigureError.
    """
    rows, swept = load_rows(results_json)
    if not spec.heatmaps and not spec.lines:
        spec = default_figures(rows, swept)
    if not spec.heatmaps and not spec.lines:
        return SweepFigures([], [])
    figure_class = _figure_class()
    out_dir = prepare_output_dir(out_dir)
    paths, notes = [], []
    for axes in _axes(spec):
        name = f"heatmap_{axes[0]}_{axes[1]}.png" if len(axes) == 2 else f"line_{axes[0]}.png"
        omitted = left_out(rows, axes)
        try:
            if len(axes) == 2:
                paths.append(heatmap(figure_class, rows, swept, axes[0], axes[1], out_dir / name, omitted))
            else:
                paths.append(line_plot(figure_class, rows, swept, axes[0], out_dir / name, omitted))
        except FigureError as error:
            notes.append(f"no {name}: {error}")
            continue
        if omitted:
            notes.append(f"{name} leaves out {omitted}")
    return SweepFigures(paths, notes)


def _axis_values(rows: Sequence[dict[str, Any]], name: str) -> list[Any]:
    values = list(dict.fromkeys(r[name] for r in rows if r[name] is not None))
    return sorted(values) if parameters()[name].numeric else values


def _facets(rows: Sequence[dict[str, Any]], names: Sequence[str]) -> list[tuple[Any, ...]]:
    return list(dict.fromkeys(tuple(r[n] for n in names) for r in rows))


def _facet_label(names: Sequence[str], values: Sequence[Any]) -> str:
    """'controller = afc, afc.c = 0.5': the parameters of a panel or line that apply to it."""
    return ", ".join(f"{n} = {format_value(v)}" for n, v in zip(names, values, strict=True) if v is not None)


def _tick(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else format_value(value)


def _thinned(count: int, most: int = 12) -> list[int]:
    """Indices of the tick labels to show: every k-th so that at most `most` remain."""
    step = max(1, math.ceil(count / most))
    return list(range(0, count, step))


def _log_ticks(low: float, high: float) -> list[float]:
    """Round ticks (1, 2, 5 x 10^k, or every digit when the range is short) within [low, high]."""
    for digits in ((1, 2, 5), (1, 2, 3, 4, 5, 6, 7, 8, 9)):
        ticks = [d * 10.0**k for k in range(math.floor(math.log10(low)) - 1, math.ceil(math.log10(high)) + 1)
                 for d in digits]
        inside = [t for t in ticks if low <= t <= high]
        if len(inside) >= 3:
            return inside
    from matplotlib.ticker import MaxNLocator

    return [float(t) for t in MaxNLocator(5).tick_values(low, high) if low <= t <= high]


def _distinct_labels(ticks: Sequence[float]) -> str:
    """A format with the fewest significant digits (at least 3) that tells the ticks apart."""
    for digits in range(3, 10):
        if len({f"{t:.{digits}g}" for t in ticks}) == len(ticks):
            return f"{{:.{digits}g}}"
    return "{:.10g}"


def _save(fig: Any, path: Path) -> Path:
    write_atomic(path, lambda file: fig.savefig(file, format="png", dpi=130, metadata={"Software": None}), binary=True)
    return path


def _heatmap_panels(rows: Sequence[dict[str, Any]], swept: Sequence[str], x: str,
                    y: str) -> tuple[list[dict[str, Any]], list[str], list[tuple[Any, ...]]]:
    """The rows a heat map over (x, y) draws, the other swept parameters and their combinations (a panel
    each); FigureError if there is no such heat map."""
    if x == y:
        raise FigureError(f"a heat map needs two different parameters, got '{x}' twice")
    for name in (x, y):
        if name not in swept:
            raise FigureError(f"heat map: '{name}' is not swept (swept: {', '.join(swept) or 'nothing'})")
    rows = _shows(rows, (x, y))
    if not rows:
        raise FigureError(f"heat map: no scenario has both '{x}' and '{y}' (they apply to different parts)")
    others = [n for n in swept if n not in (x, y) and any(r[n] is not None for r in rows)]
    facets = _facets(rows, others)
    if len(facets) > MAX_PANELS:
        raise FigureError(f"heat map {x} x {y} would need {len(facets)} panels (one per value of "
                          f"{', '.join(others)}); fix some of them or draw another pair")
    return rows, others, facets


def _line_series(rows: Sequence[dict[str, Any]], swept: Sequence[str],
                 x: str) -> tuple[list[dict[str, Any]], list[str], list[tuple[Any, ...]]]:
    """The rows a line plot over x draws, the other swept parameters and their combinations (a line each);
    FigureError if there is no such plot."""
    if x not in swept:
        raise FigureError(f"line plot: '{x}' is not swept (swept: {', '.join(swept) or 'nothing'})")
    if not parameters()[x].numeric:
        raise FigureError(f"line plot: '{x}' is not numeric; use it in a heat map instead")
    rows = _shows(rows, (x,))
    others = [n for n in swept if n != x and any(r[n] is not None for r in rows)]
    series = _facets(rows, others)
    if len(series) > MAX_LINES:
        raise FigureError(f"line plot of {x} would need {len(series)} lines (one per value of "
                          f"{', '.join(others)}); fix some of them")
    return rows, others, series


def check_figures(spec: FigureSpec, points: Sequence[dict[str, Any]]) -> None:
    """FigureError for the first figure of spec that a sweep of these points could not draw, whatever its
    results (checked before it runs)."""
    swept = varying(points)
    rows = [_hashable(point) for point in points]
    for axes in _axes(spec):
        if len(axes) == 2:
            _heatmap_panels(rows, swept, axes[0], axes[1])
        else:
            _line_series(rows, swept, axes[0])


def heatmap(figure_class: Any, rows: Sequence[dict[str, Any]], swept: Sequence[str], x: str, y: str,
            path: Path, omitted: str | None = None) -> Path:
    """One heat map of mean track error over (x, y), a panel per combination of the other swept parameters.

    omitted: what it leaves out (`left_out`), said in its title.
    """
    import numpy as np
    from matplotlib.colors import LogNorm
    from matplotlib.patches import Patch, Rectangle
    from matplotlib.ticker import FuncFormatter

    rows, others, facets = _heatmap_panels(rows, swept, x, y)
    xs, ys = _axis_values(rows, x), _axis_values(rows, y)
    grids = []
    for facet in facets:
        value = np.full((len(ys), len(xs)), np.nan)
        unstable = np.zeros((len(ys), len(xs)), dtype=bool)
        for r in rows:
            if tuple(r[n] for n in others) != facet:
                continue
            i, j = ys.index(r[y]), xs.index(r[x])
            if r["stable"]:
                value[i, j] = r["mean_error_m"] * 1e3
            else:
                unstable[i, j] = True
        grids.append((value, unstable))
    finite = np.concatenate([v[np.isfinite(v)] for v, _ in grids]) if grids else np.array([])
    positive = finite[finite > 0]
    norm = LogNorm(vmin=positive.min(), vmax=max(positive.max(), positive.min() * 1.0001)) if positive.size else None
    columns = math.ceil(math.sqrt(len(facets)))
    rows_n = math.ceil(len(facets) / columns)
    fig = figure_class(figsize=(0.5 + 4.6 * columns, 0.9 + 3.6 * rows_n), layout="constrained")
    axes = fig.subplots(rows_n, columns, squeeze=False)
    mesh = None
    for k, (facet, (value, unstable)) in enumerate(zip(facets, grids, strict=True)):
        ax = axes[k // columns][k % columns]
        mesh = ax.pcolormesh(np.arange(len(xs) + 1), np.arange(len(ys) + 1), np.ma.masked_invalid(value),
                             norm=norm, cmap="viridis", shading="flat")
        for i, j in zip(*np.nonzero(unstable), strict=True):
            ax.add_patch(Rectangle((j, i), 1, 1, facecolor="0.82", edgecolor="0.45", hatch="xx", lw=0.0))
        xk, yk = _thinned(len(xs)), _thinned(len(ys))
        ax.set_xticks(np.array(xk) + 0.5, [_tick(xs[i]) for i in xk], rotation=90 if len(xk) > 8 else 0, fontsize=8)
        ax.set_yticks(np.array(yk) + 0.5, [_tick(ys[i]) for i in yk], fontsize=8)
        ax.set_xlabel(_axis_label(x))
        ax.set_ylabel(_axis_label(y))
        ax.set_title(_facet_label(others, facet), fontsize=10)
    for k in range(len(facets), rows_n * columns):
        axes[k // columns][k % columns].set_visible(False)
    if mesh is not None and norm is not None:
        bar = fig.colorbar(mesh, ax=axes, label="mean track error [mm]", shrink=0.85)
        ticks = _log_ticks(float(norm.vmin), float(norm.vmax))  # type: ignore[arg-type]
        bar.set_ticks(ticks)
        label = _distinct_labels(ticks)
        bar.ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: label.format(v)))
        bar.ax.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
    fig.legend(handles=[Patch(facecolor="0.82", edgecolor="0.45", hatch="xx", label="unstable")],
               loc="outside lower center", frameon=False, fontsize=9)
    _title(fig, rows, swept, omitted)
    return _save(fig, path)


def _title(fig: Any, rows: Sequence[dict[str, Any]], swept: Sequence[str], omitted: str | None) -> None:
    """What every scenario drawn shares (beyond the defaults) above the figure, and what it leaves out."""
    held = _held(rows, swept)
    lines = [f"mean track error{', ' + held if held else ''}", *([f"not shown: {omitted}"] if omitted else [])]
    fig.suptitle("\n".join(lines), fontsize=9, color="0.2", wrap=True)


def _held(rows: Sequence[dict[str, Any]], swept: Sequence[str]) -> str:
    """The parameters no scenario of rows varies, where they say something: the controller and the disturbance,
    and any other not at its default ('controller=afc, disturbance=torque, duration_s=5.0')."""
    shared = []
    for name, parameter in parameters().items():
        values = {json.dumps(r.get(name), sort_keys=True) for r in rows}
        value = rows[0].get(name) if rows else None
        if name in swept or len(values) != 1 or value is None:
            continue
        if name in ("controller", "disturbance") or json.dumps(value) != json.dumps(parameter.default):
            shared.append(f"{name}={f'{value:.6g}' if isinstance(value, float) else format_value(value)}")
    return ", ".join(shared)


def _axis_label(name: str) -> str:
    """A parameter's name with its unit, if it has one and its name does not say it: 'afc.kp [s^-2]'."""
    info = parameters()[name].info
    unit = info.unit if info is not None and info.unit not in ("", "-") else ""
    return f"{name} [{unit}]" if unit and not name.lower().endswith(f"_{unit.lower()}") else name


def line_plot(figure_class: Any, rows: Sequence[dict[str, Any]], swept: Sequence[str], x: str, path: Path,
              omitted: str | None = None) -> Path:
    """Mean track error against x, one line per combination of the other swept parameters.

    omitted: what it leaves out (`left_out`), said in its title.
    """
    from matplotlib.ticker import FuncFormatter, LogLocator

    rows, others, series = _line_series(rows, swept, x)
    lines = []
    for facet in series:
        members = sorted((r for r in rows if tuple(r[n] for n in others) == facet), key=lambda r: r[x])
        lines.append((facet, members))
    any_unstable = any(not r["stable"] for _, members in lines for r in members)
    fig = figure_class(figsize=(7.0, 4.6 if any_unstable else 4.2), layout="constrained")
    if any_unstable:  # a strip above the plot: one row of crosses per line where it is unstable
        strip, ax = fig.subplots(2, 1, sharex=True, height_ratios=(1, 6))
    else:
        strip, ax = None, fig.subplots()
    for k, ((facet, members), color) in enumerate(zip(lines, (f"C{i % 10}" for i in range(len(lines))))):
        xs = [r[x] for r in members]
        ys = [r["mean_error_m"] * 1e3 if r["stable"] else math.nan for r in members]
        label = _facet_label(others, facet) or "mean track error"
        ax.plot(xs, ys, marker="o", ms=3, lw=1.2, color=color, label=label)
        bad = [r[x] for r in members if not r["stable"]]
        if strip is not None and bad:
            strip.plot(bad, [k] * len(bad), ls="none", marker="x", ms=5, mew=1.3, color=color)
    if strip is not None:
        strip.set_ylim(len(lines) - 0.5, -0.5)
        strip.set_yticks([])
        strip.set_ylabel("unstable", rotation=0, ha="right", va="center", fontsize=9)
        strip.grid(True, axis="x", lw=0.3, alpha=0.5)
    ax.set_yscale("log")
    if not any(r["stable"] for _, members in lines for r in members):  # nothing to scale the axis to
        ax.set_ylim(0.1, 10.0)
        ax.text(0.5, 0.5, "no stable scenario: each is marked in the strip above", transform=ax.transAxes,
                ha="center", va="center", color="0.3")
    ax.set_xlabel(_axis_label(x))
    ax.set_ylabel("mean track error [mm]")
    ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    ax.legend(fontsize=8, frameon=False, loc="best")
    _title(fig, rows, swept, omitted)
    return _save(fig, path)
