"""Does the real rerun viewer show every series of a bench recording? Screenshots of each tab, checked.

    python benchmarks/viewer_check.py [--duration 2] [--controllers afc,pd] [-p NAME=VALUE ...] [--figures benchmarks/figures]

Runs `afc-mujoco bench --duration D --controllers C --out DIR`, then starts an X server of its own
(Xvfb on a free display, with the Composite extension, without which the viewer's window stays
black) and on it the `rerun` viewer that the rerun-sdk wheel installs next to Python, on Mesa's
software Vulkan (`WGPU_BACKEND=vulkan`), with `--new` (a viewer of its own on a free port, never
one someone else runs) and fresh XDG folders (no viewer state stored by an earlier run counts).
It clicks each tab of the stored layout (xdotool), waits until the screen is still, saves the
screenshot as FIGURES/viewer_{n}_{tab}.png and checks it against the layout
(`afc_mujoco.recording.layout.tabs`):

- the file's tabs are the layout's, and the tab bar shows as many;
- each tab shows as many rows of views as the layout has (found by their separator lines);
- in each view's rectangle, every series the view shows (every enabled legend entry) has pixels
  of its exact colour (±COLOR_TOLERANCE) in at least MIN_SPAN of the rectangle's pixel columns:
  a time series along most of its run, a path or an arm across the plane. A series hidden
  under another, cut off, or not drawn fails (a case that diverged, recorded up to its
  divergence per results.json, needs only to show);
- in a 2D view, no series of a stable case reaches the scene's edge (inside the rulers): the arm
  and the paths are inside.

Exits 1 with one line per failure. Ends only what it started (its X server and its viewer,
each by the id of the process group it started). Needs Pillow (it comes with the `plot` extra)
and the Debian packages .ci/run installs (xvfb, xdotool, imagemagick, mesa-vulkan-drivers, ...).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from afc_mujoco.paper.bench import field_scenarios
from afc_mujoco.paper.table import DISTURBANCE_CASES
from afc_mujoco.recording import RECORDING_FILE
from afc_mujoco.recording.layout import Tab, View, tabs

SCREEN = (1920, 1080)  # [px]
COLOR_TOLERANCE = 10  # per channel, 0-255
MIN_SPAN = {"TimeSeries": 0.5, "2D": 0.1}  # of a view's pixel columns that a series must cover
EDGE_PX = 3  # a 2D series this close to its view's edge is cut off
TITLE_PX = 30  # a view's title bar [px]
TAB_BAR_PX = 30  # the bar of tabs above the first row of views [px]
RULERS_PX = (40, 22)  # a 2D view's rulers along its left and bottom edges [px]: the scene is inside them
SEPARATOR = 53  # grey level of the lines between the viewer's panels and views
ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Rect:
    """A rectangle of the screen [px]: left, top (inclusive), right, bottom (exclusive)."""

    x0: int
    y0: int
    x1: int
    y1: int


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=2.0, help="bench's simulated time [s]")
    parser.add_argument("--controllers", default="afc,pd", help="bench's --controllers")
    parser.add_argument("--param", "-p", action="append", default=[],
                        help="bench's -p NAME=VALUE (repeatable), e.g. sensors=lab to see the Sensors tabs, "
                             "arm=puma560 to check another arm's recording")
    parser.add_argument("--figures", type=Path, default=ROOT / "benchmarks" / "figures",
                        help="folder for the screenshots viewer_*.png")
    args = parser.parse_args()
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="viewer-check-") as work:
        out = Path(work) / "bench"
        subprocess.run([sys.executable, "-m", "afc_mujoco", "bench", "--duration", str(args.duration),
                        "--controllers", args.controllers, "--out", str(out),
                        *(f"--param={p}" for p in args.param)],
                       check=True, stdout=subprocess.DEVNULL)
        scenarios = field_scenarios(args.controllers, ",".join(DISTURBANCE_CASES),
                                    [f"duration_s={args.duration!r}", *args.param])
        layout = tabs(scenarios)
        lasted = run_fractions(out / "results.json", args.duration)
        failures = check_stored_tabs(out / RECORDING_FILE, layout)
        args.figures.mkdir(parents=True, exist_ok=True)
        with x_server() as display, viewer(out / RECORDING_FILE, display, Path(work)) as screen:
            failures += check_tabs(screen, layout, lasted, args.figures)
    for failure in failures:
        print(f"FAIL {failure}")
    print(f"viewer check: {len(layout)} tabs, {sum(len(r) for t in layout for r in t.rows)} views, "
          f"{len(failures)} failures, {time.perf_counter() - start:.0f} s")
    return 1 if failures else 0


# --- the X server and the viewer ---------------------------------------------------------------------

@contextmanager
def x_server() -> Iterator[str]:
    """An Xvfb of our own on a free display (it picks the number and tells it); its display name."""
    read, write = os.pipe()
    process = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write), "-screen", "0", f"{SCREEN[0]}x{SCREEN[1]}x24", "-extension", "Composite",
         "-nolisten", "tcp"], pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True)
    os.close(write)
    try:
        with os.fdopen(read) as told:
            number = told.readline().strip()
        if not number:
            raise RuntimeError("Xvfb did not start")
        yield f":{number}"
    finally:
        _end(process)


class Screen:
    """The viewer's window on our display: screenshots and clicks."""

    def __init__(self, env: dict[str, str]) -> None:
        self.env = env

    def shot(self) -> tuple[bytes, np.ndarray]:
        """A screenshot: the PNG and its pixels (height, width, 3)."""
        png = subprocess.run(["import", "-window", "root", "png:-"], env=self.env, check=True,
                             capture_output=True).stdout
        return png, np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)

    def still(self, timeout_s: float = 60.0) -> tuple[bytes, np.ndarray]:
        """A screenshot once two in a row, 1.5 s apart, are the same (software rendering: a tab of
        many plots takes seconds to draw)."""
        deadline = time.monotonic() + timeout_s
        png, last = self.shot()
        while time.monotonic() < deadline:
            time.sleep(1.5)
            png, now = self.shot()
            if np.array_equal(now, last):
                break
            last = now
        return png, last

    def click(self, x: int, y: int) -> None:
        """Click at (x, y), clear the selection the click makes (Escape), and park the pointer on
        the empty top bar, where hovering shows nothing."""
        self.xdotool("mousemove", str(x), str(y))
        time.sleep(0.3)
        self.xdotool("click", "1")
        time.sleep(0.3)
        self.xdotool("key", "Escape")
        self.xdotool("mousemove", "300", "14")

    def xdotool(self, *args: str) -> str:
        return subprocess.run(["xdotool", *args], env=self.env, check=True, capture_output=True, text=True).stdout


@contextmanager
def viewer(recording: Path, display: str, work: Path) -> Iterator[Screen]:
    """The rerun viewer next to Python, showing recording on display, in a window of the screen's size."""
    executable = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if executable is None:
        raise RuntimeError("no `rerun` command (it comes with the rerun-sdk package)")
    env = {**os.environ, "DISPLAY": display, "WGPU_BACKEND": "vulkan"}
    for name in ("XDG_RUNTIME_DIR", "XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME"):
        folder = work / name.lower()
        folder.mkdir(mode=0o700)
        env[name] = str(folder)
    log = open(work / "rerun.log", "wb")
    process = subprocess.Popen([executable, "--new", str(recording)], env=env, stdout=log, stderr=log,
                               stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        screen = Screen(env)
        window = _window(screen, process)
        screen.xdotool("windowmove", window, "0", "0")
        screen.xdotool("windowsize", window, str(SCREEN[0]), str(SCREEN[1]))
        _focus(screen, window)  # no window manager: keys go to the focused window
        yield screen
    finally:
        _end(process)
        log.close()


def _focus(screen: Screen, window: str, timeout_s: float = 30.0) -> None:
    """Give the window the keyboard focus, once the X server lets it have it (a window is found before it is
    viewable, and X refuses the focus until then: `xdotool windowfocus` exited 1 in a CI run of 2026-12-25)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            screen.xdotool("windowfocus", window)
            return
        except subprocess.CalledProcessError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def _window(screen: Screen, process: subprocess.Popen, timeout_s: float = 90.0) -> str:
    """The id of the viewer's window, once it is there and shown (ours is the only X client on the display)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"the viewer exited with code {process.returncode}")
        found = subprocess.run(["xdotool", "search", "--onlyvisible", "--name", "Rerun"], env=screen.env,
                               capture_output=True, text=True).stdout.split()
        if found:
            return found[0]
        time.sleep(1.0)
    raise RuntimeError("the viewer's window did not appear")


def _end(process: subprocess.Popen) -> None:
    """End a process we started, and what it started, by the id of its process group; reap it."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


# --- what the screen must show ---------------------------------------------------------------------------

def check_stored_tabs(recording: Path, layout: list[Tab]) -> list[str]:
    """The tabs of the blueprint stored in the file, in order, are the layout's."""
    from rerun.chunk import RrdReader

    reader = RrdReader(recording)
    names: dict[str, str] = {}
    order: list[str] = []
    for chunk in reader.stream(store=reader.blueprints()[0]).collect().stream():
        batch = chunk.to_record_batch()
        parts = chunk.entity_path.strip("/").split("/")
        if parts[0] != "container":
            continue
        if "ContainerBlueprint:display_name" in batch.schema.names:
            names[parts[1]] = batch.column("ContainerBlueprint:display_name").to_pylist()[-1][0]
        if "ContainerBlueprint:active_tab" in batch.schema.names:
            order = [item.split("/")[1] for item in batch.column("ContainerBlueprint:contents").to_pylist()[-1]]
    stored = [names.get(i, "?") for i in order]
    expected = [t.name for t in layout]
    return [] if stored == expected else [f"stored tabs {stored} are not the layout's {expected}"]


def run_fractions(results: Path, duration_s: float) -> dict[str, float]:
    """Each case's path (`/{controller}/{disturbance}`) -> the part of the run it lasted (1: stable;
    a diverged case is recorded up to its divergence)."""
    cases = json.loads(results.read_text())["cases"]
    return {f"/{c['controller']}/{c['disturbance'].replace('+', '_')}": (
        1.0 if c["diverged_at_s"] is None else c["diverged_at_s"] / duration_s) for c in cases}


def check_tabs(screen: Screen, layout: list[Tab], lasted: dict[str, float], figures: Path) -> list[str]:
    """Click through the tabs; save and check a screenshot of each."""
    deadline = time.monotonic() + 120.0
    titles: list[tuple[int, int, int]] = []
    while len(titles) != len(layout) and time.monotonic() < deadline:  # the file loads, the layout shows
        time.sleep(1.0)
        _, image = screen.still()
        titles = tab_titles(image)
    if len(titles) != len(layout):
        return [f"the tab bar shows {len(titles)} tabs, the layout has {len(layout)}"]
    failures = []
    for number, (tab, (left, right, y)) in enumerate(zip(layout, titles, strict=True), start=1):
        for _ in range(3):  # a click while the viewer draws may be lost: try again
            if active_tab(image, titles) == number - 1:
                break
            screen.click((left + right) // 2, y)
            deadline = time.monotonic() + 20.0
            while active_tab(image, titles) != number - 1 and time.monotonic() < deadline:
                time.sleep(0.5)
                _, image = screen.shot()
        if active_tab(image, titles) != number - 1:
            failures.append(f"{tab.name}: clicking its tab did not show it")
            continue
        png, image = screen.still()
        slug = re.sub(r"[^a-z0-9]+", "_", tab.name.lower()).strip("_")
        (figures / f"viewer_{number}_{slug}.png").write_bytes(png)
        failures += [f"{tab.name}: {f}" for f in check_tab(image, tab, lasted)]
    return failures


def tab_titles(image: np.ndarray) -> list[tuple[int, int, int]]:
    """The tabs in the tab bar under the top panel, as (left, right, middle row) [px]: runs of
    bright pixels (an icon and a title) more than 12 px apart."""
    lines = _separators(image)
    if not lines:
        return []
    top = lines[0] + 1
    band = image[top + 2: top + TAB_BAR_PX - 2].max(axis=2).max(axis=0)
    columns = np.flatnonzero(band > 100)
    if not len(columns):
        return []
    breaks = np.flatnonzero(np.diff(columns) > 12)
    starts = np.concatenate([[columns[0]], columns[breaks + 1]])
    ends = np.concatenate([columns[breaks], [columns[-1]]])
    return [(int(a), int(b) + 1, top + TAB_BAR_PX // 2) for a, b in zip(starts, ends, strict=True)]


def active_tab(image: np.ndarray, titles: list[tuple[int, int, int]]) -> int:
    """Which tab is shown: the one whose title is brightest (white; the others grey)."""
    y = titles[0][2]
    band = image[y - TAB_BAR_PX // 2 + 2: y + TAB_BAR_PX // 2 - 2].max(axis=2)
    return int(np.argmax([band[:, a:b].mean() for a, b, _ in titles]))


def check_tab(image: np.ndarray, tab: Tab, lasted: dict[str, float]) -> list[str]:
    """Every view of the tab in its rectangle: rows between the separator lines, views of equal width."""
    lines = _separators(image)
    bounds = list(zip(lines[:-1], lines[1:], strict=True))
    if len(bounds) != len(tab.rows):
        return [f"{len(bounds)} rows of views on the screen, the layout has {len(tab.rows)}"]
    failures = []
    for r, (row, (top, bottom)) in enumerate(zip(tab.rows, bounds, strict=True)):
        y0 = top + 1 + (TAB_BAR_PX if r == 0 else 0) + TITLE_PX
        width = image.shape[1] / len(row)
        for i, view in enumerate(row):
            rect = Rect(int(i * width) + 2, y0, int((i + 1) * width) - 2, bottom - 1)
            failures += [f"'{view.name}': {f}" for f in check_view(image, view, rect, lasted)]
    return failures


def check_view(image: np.ndarray, view: View, rect: Rect, lasted: dict[str, float]) -> list[str]:
    """Each series the view shows covers MIN_SPAN of the rectangle's columns in its colour (a case that
    diverged, recorded up to its divergence: some); in 2D, the scene inside the rulers, each series
    of a stable case stays off the edges."""
    if view.kind not in MIN_SPAN:
        return []
    if view.kind == "2D":
        rect = Rect(rect.x0 + RULERS_PX[0], rect.y0, rect.x1, rect.y1 - RULERS_PX[1])
    pixels = image[rect.y0:rect.y1, rect.x0:rect.x1]
    failures = []
    for line in (line for line in view.lines if line.shown):
        match = np.abs(pixels - np.array(line.color, dtype=np.int16)).max(axis=2) <= COLOR_TOLERANCE
        span, stable = match.any(axis=0).mean(), lasted.get(_case(line.entity), 1.0) == 1.0
        least = MIN_SPAN[view.kind] if stable else 1.0 / match.shape[1]  # a diverged case: shown at all
        if span < least:
            failures.append(f"'{line.legend}' {line.color} shows in {span:.0%} of the view's width "
                            f"(at least {least:.0%})")
        elif view.kind == "2D" and stable:
            rows, columns = np.flatnonzero(match.any(axis=1)), np.flatnonzero(match.any(axis=0))
            h, w = match.shape
            if (rows[0] < EDGE_PX or columns[0] < EDGE_PX or rows[-1] >= h - EDGE_PX
                    or columns[-1] >= w - EDGE_PX):
                failures.append(f"'{line.legend}' reaches the view's edge: cut off")
    return failures


def _case(entity: str) -> str:
    """The case path an entity lies under (`/afc/none/plane/arm` -> `/afc/none`)."""
    return "/".join(entity.split("/")[:3])


def _separators(image: np.ndarray) -> list[int]:
    """Rows of the lines across the whole screen: under the top panel, between rows of views, over the time panel."""
    grey = image[..., 0]
    across = (np.abs(grey - SEPARATOR) <= 1).mean(axis=1) > 0.97
    return [int(y) for y in np.flatnonzero(across)]


if __name__ == "__main__":
    sys.exit(main())
