"""What a sweep runs: a grid of scenario parameters, from command-line options and/or a TOML file.

Every parameter of a scenario has a name (`sweep.parameters`: the parts' own fields, e.g.
`afc.c`). A sweep gives some of them a list of values; the scenarios are every combination of
those lists (the last parameter given varies fastest), the other parameters keep their
defaults. A parameter that does not apply to a scenario (`afc.c` to PD, `spring.stiffness_n_per_m`
without a spring) is left out of that scenario (shown empty in the results), and combinations
that differ only in such parameters are one scenario. Bad input raises `SweepError`, one line
naming the key and the bad value. How values are written: `sweep.parameters`.

TOML file schema (every table optional; unknown tables or keys are errors):

    [grid]                      # or [[grid]] several times: the scenarios of each, in order
    controller = ["afc", "pd", "my_controller.py:MyController"]   # built-in names or references
    "afc.c" = "0.2:1.6:8"       # any parameter, values as in sweep.parameters
    pd.kd = [2.5, 5.0]          # unquoted, a TOML dotted key: the same as "pd.kd"

    [figures]
    heatmap = ["afc.c", "timestep_s"]   # one heat map (or a list of such pairs)
    line = "afc.c"                      # one line plot (or a list of names)

Command-line `--param` options apply to every grid of the file, replacing a key it sets. The
`controller` key is read first, so that a user's controller's parameters are known to the rest.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from afc_mujoco.errors import AfcMujocoError, ArmFitError
from afc_mujoco.limits import check_scenario_count
from afc_mujoco.sweep.parameters import (
    ALIASES,
    SENSOR_RULES,
    Parameter,
    Point,
    SweepError,
    Value,
    build_scenario,
    expand_preset,
    normalise,
    parameters,
    parse_text,
    toml_values,
    unique,
)

# --- the specification --------------------------------------------------------------------------


@dataclass(frozen=True)
class Grid:
    """Ordered (parameter name, values) axes; the scenarios are their product.

    shared: names set for every grid at once (command-line options), which need to apply to
    some scenario of the whole sweep rather than of this grid.
    """

    axes: tuple[tuple[str, tuple[Value, ...]], ...]
    shared: frozenset[str] = frozenset()

    def replaced(self, name: str, values: tuple[Value, ...]) -> Grid:
        """This grid with one shared axis set (replaced in place, or added at the end)."""
        axes = [(n, values if n == name else v) for n, v in self.axes]
        if name not in dict(self.axes):
            axes.append((name, values))
        return Grid(tuple(axes), self.shared | {name})


@dataclass(frozen=True)
class FigureSpec:
    """Heat maps (pairs of parameter names) and line plots (one name each) to draw."""

    heatmaps: tuple[tuple[str, str], ...] = ()
    lines: tuple[str, ...] = ()


@dataclass(frozen=True)
class SweepSpec:
    """Grids of scenario parameters (their union, in order) and the figures wanted."""

    grids: tuple[Grid, ...] = field(default_factory=lambda: (Grid(()),))
    figures: FigureSpec = field(default_factory=FigureSpec)

    def points(self) -> list[Point]:
        """Every scenario's parameters, in grid order, without duplicates.

        More combinations than `limits.MAX_SCENARIOS` are refused before any is built.
        """
        check_scenario_count(sum(math.prod(len(values) for _, values in grid.axes) for grid in self.grids))
        seen: dict[str, Point] = {}
        shared_used: set[str] = set()
        for grid in self.grids:
            names = [name for name, _ in grid.axes]
            used: set[str] = set()
            for combination in itertools.product(*(values for _, values in grid.axes)):
                point = expand_preset(dict(zip(names, combination, strict=True)))
                normalised = normalise(point)
                used.update(n for n in names if normalised[n] is not None)
                seen.setdefault(json.dumps(normalised), normalised)
            shared_used |= used & grid.shared
            for name in names:
                if name not in used and name not in grid.shared:
                    _never_applies(name, " of its grid")
        for name in {n for g in self.grids for n in g.shared} - shared_used:
            _never_applies(name, "")
        return list(seen.values())


def _never_applies(name: str, where: str) -> None:
    raise SweepError(f"parameter '{name}' applies only to {parameters()[name].applies_text}, "
                     f"and no scenario{where} has it")


def fingerprint(points: Sequence[Point]) -> str:
    """A digest of the scenario list: equal for equal sweeps, whatever the spec's spelling."""
    return hashlib.sha256(json.dumps(points).encode()).hexdigest()[:16]


# --- building a specification -------------------------------------------------------------------


def _parameter(name: str, where: str) -> Parameter:
    table = parameters()
    name = ALIASES.get(name, name)
    if name in table:
        return table[name]
    close = difflib.get_close_matches(name, [*table, *ALIASES], n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else " (see --list-parameters)"
    raise SweepError(f"{where}unknown parameter '{name}'{hint}")


def _check_values(parameter: Parameter, values: Sequence[Value]) -> None:
    """Each value on its own must make a valid scenario (defaults elsewhere)."""
    probe: dict[str, Value] = {}
    if parameter.scope == "controller":
        probe["controller"] = parameter.part
    elif parameter.scope == "disturbance":
        probe["disturbance"] = parameter.part
    elif parameter.name in SENSOR_RULES:  # with the choice of the others that makes it act
        probe.update({f"sensors.{name}": value for name, value in SENSOR_RULES[parameter.name].example.items()})
    for value in values:
        if parameter.name in ("timestep_s", "duration_s") and isinstance(value, float) and value > 0:
            other = "duration_s" if parameter.name == "timestep_s" else "timestep_s"
            probe[other] = value  # check the value's own domain, not its pairing with the default
        try:
            build_scenario({**probe, parameter.name: value})
        except ArmFitError:
            continue  # fits another arm: the scenarios it makes are checked with their arm (`scenarios_of`)
        except AfcMujocoError as error:
            raise SweepError(f"parameter '{parameter.name}': {value!r} is not allowed: {error}") from None


def parse_param_option(text: str) -> tuple[str, tuple[Value, ...]]:
    """One `--param NAME=VALUES` option: (name, values)."""
    name, sep, values = text.partition("=")
    if not sep:
        raise SweepError(f"--param needs NAME=VALUES (e.g. afc.c=0.2:1.6:8), got '{text}'")
    parameter = _parameter(name.strip(), "--param: ")
    parsed = unique(parse_text(parameter, values))
    _check_values(parameter, parsed)
    return parameter.name, parsed


def _figures_from_toml(table: Any, where: str) -> FigureSpec:
    if not isinstance(table, dict):
        raise SweepError(f"{where}[figures] must be a table")
    unknown = set(table) - {"heatmap", "line"}
    if unknown:
        raise SweepError(f"{where}[figures] unknown key '{sorted(unknown)[0]}' (known: heatmap, line)")
    heatmaps: list[tuple[str, str]] = []
    raw = table.get("heatmap", [])
    if not isinstance(raw, list):
        raise SweepError(f"{where}[figures] heatmap must be a pair of parameter names or a list of pairs, got {raw!r}")
    pairs = [raw] if raw and all(isinstance(x, str) for x in raw) else raw
    for pair in pairs:
        if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(x, str) for x in pair)):
            raise SweepError(f"{where}[figures] heatmap must be a pair of parameter names, got {pair!r}")
        heatmaps.append(tuple(_parameter(x, f"{where}[figures] heatmap: ").name for x in pair))  # type: ignore[arg-type]
    raw_lines = table.get("line", [])
    lines = [raw_lines] if isinstance(raw_lines, str) else raw_lines
    if not isinstance(lines, list) or not all(isinstance(x, str) for x in lines):
        raise SweepError(f"{where}[figures] line must be a parameter name or a list of names, got {raw_lines!r}")
    return FigureSpec(tuple(heatmaps), tuple(_parameter(x, f"{where}[figures] line: ").name for x in lines))


def _grid_from_toml(table: Any, where: str) -> Grid:
    if not isinstance(table, dict):
        raise SweepError(f"{where}[grid] must be a table of parameters")
    axes = []
    keys: dict[str, str] = {}
    for key, raw in sorted(_flat(table), key=lambda item: item[0] != "controller"):  # parts first: module doc
        parameter = _parameter(key, f"{where}[grid] ")
        if parameter.name in keys:
            raise SweepError(f"{where}[grid] parameter '{parameter.name}' given twice (as '{keys[parameter.name]}' "
                             f"and '{key}')")
        keys[parameter.name] = key
        try:
            values = unique(toml_values(parameter, raw))
            _check_values(parameter, values)
        except SweepError as error:
            raise SweepError(f"{where}[grid] {error}") from None
        axes.append((parameter.name, values))
    return Grid(tuple(axes))


def _flat(table: dict[str, Any]) -> list[tuple[str, Any]]:
    """A grid table's (key, value) pairs, TOML's dotted keys joined back: `afc.c = 1` (table afc, key c) is "afc.c"."""
    flat: list[tuple[str, Any]] = []
    for key, raw in table.items():
        if isinstance(raw, dict) and "." not in key and ALIASES.get(key, key) not in parameters():
            flat += [(f"{key}.{sub}", value) for sub, value in raw.items()]
        else:
            flat.append((key, raw))
    return flat


MAX_SPEC_BYTES = 1 << 20  # a sweep file is a few lines; anything larger is a mistake


def load_spec_file(path: Path) -> SweepSpec:
    """A sweep specification from a TOML file (schema in the module docstring)."""
    where = f"sweep file '{path}': "
    file = Path(path)
    if file.exists() and not file.is_file():  # a folder, a pipe, /dev/zero
        raise SweepError(f"{where}cannot read it: not a file")
    try:
        text = file.read_text(encoding="utf-8") if file.stat().st_size <= MAX_SPEC_BYTES else None
    except OSError as error:
        raise SweepError(f"{where}cannot read it: {error.strerror or error}") from None
    except UnicodeDecodeError as error:
        raise SweepError(f"{where}not valid TOML: {error}") from None
    if text is None:
        raise SweepError(f"{where}cannot read it: larger than {MAX_SPEC_BYTES >> 20} MB, which no sweep file is")
    try:
        data = tomllib.loads(text)
    except (ValueError, RecursionError) as error:  # TOMLDecodeError, a 5000-digit integer, [[[[…]]]]
        raise SweepError(f"{where}not valid TOML: {error}") from None
    unknown = set(data) - {"grid", "figures"}
    if unknown:
        raise SweepError(f"{where}unknown table or key '{sorted(unknown)[0]}' (known: grid, figures)")
    if "grid" not in data:
        raise SweepError(f"{where}no [grid] table: nothing to sweep")
    raw_grids = data["grid"]
    tables = raw_grids if isinstance(raw_grids, list) else [raw_grids]
    grids = tuple(_grid_from_toml(_arm_files_beside(t, file.parent), where) for t in tables) or (Grid(()),)
    figures = _figures_from_toml(data["figures"], where) if "figures" in data else FigureSpec()
    return SweepSpec(grids=grids, figures=figures)


def _arm_files_beside(table: Any, folder: Path) -> Any:
    """The grid table with relative arm files (`arm = "my_arm.xml"`) read from the TOML file's folder."""
    if not isinstance(table, dict) or "arm" not in table:
        return table
    def beside(value: Any) -> Any:
        if isinstance(value, str) and value.lower().endswith(".xml") and not Path(value).is_absolute():
            return str(folder / value)
        return value
    arm = table["arm"]
    return {**table, "arm": [beside(v) for v in arm] if isinstance(arm, list) else beside(arm)}


def build_spec(
    file: Path | None = None,
    params: Sequence[str] = (),
    *,
    heatmaps: Sequence[str] = (),
    lines: Sequence[str] = (),
) -> SweepSpec:
    """The sweep of a TOML file (optional) with `--param` options applied to each of its grids.

    heatmaps: "X,Y" pairs and lines: names, added to the file's figures.
    """
    if isinstance(params, str):  # one string would be read character by character
        raise TypeError(f"params is a sequence of 'NAME=VALUES' strings, got the string {params!r}: pass [{params!r}]")
    spec = load_spec_file(file) if file is not None else SweepSpec()
    grids = list(spec.grids)
    given: set[str] = set()
    ordered = sorted(params, key=lambda p: p.partition("=")[0].strip() != "controller")  # parts first
    options = [parse_param_option(p) for p in ordered]
    for name, values in options:
        if name in given:
            raise SweepError(f"--param: parameter '{name}' given twice")
        given.add(name)
        grids = [g.replaced(name, values) for g in grids]
    figure_pairs = list(spec.figures.heatmaps)
    for text in heatmaps:
        names = [n.strip() for n in text.split(",")]
        if len(names) != 2:
            raise SweepError(f"--heatmap needs two parameter names X,Y, got '{text}'")
        figure_pairs.append(tuple(_parameter(n, "--heatmap: ").name for n in names))  # type: ignore[arg-type]
    figure_lines = [*spec.figures.lines, *(_parameter(n.strip(), "--line: ").name for n in lines)]
    return SweepSpec(grids=tuple(grids), figures=FigureSpec(tuple(dict.fromkeys(figure_pairs)),
                                                           tuple(dict.fromkeys(figure_lines))))
