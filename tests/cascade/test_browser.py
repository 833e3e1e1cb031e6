"""A real browser (Playwright driving Debian's chromium, WebGL on SwiftShader) loads the demo's
live MeshCat page and its recorded static HTML, and reads the scene through the page's own
JavaScript (meshcat's global ``viewer``).

Skipped when chromium or Playwright is absent (CI installs Debian's chromium; there is no
Playwright browser download here).
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from pneutrunk.cascade.config import default_config
from pneutrunk.cascade.demo import demo_goals, run_demo
from pneutrunk.cascade.model import build_chain
from pneutrunk.cascade.runtime.runtime import Chain
from pneutrunk.cascade.viewer import TRAIL_PIECE_FRAMES, ChainViewer, pressure_colour

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
playwright_api = pytest.importorskip("playwright.sync_api",
                                     reason="playwright is not installed (pip install -e .[test])")
pytestmark = pytest.mark.skipif(CHROMIUM is None,
                                reason="chromium is not installed (CI installs Debian's)")

#: Scene-tree paths (below meshcat's root) that every chain view holds, with the three.js type
#: of the object drawn there.
CHAIN_OBJECTS = {("chain", "base_plate"): "Mesh", ("legend",): "Mesh", ("goal", "ball"): "Mesh",
                 ("goal", "triad"): "LineSegments", ("labels", "n0"): "Mesh",
                 **{("chain", f"m{k}", "plate", "geom"): "Mesh" for k in (1, 2, 3)},
                 **{("chain", f"m{k}", "plate", "number"): "Mesh" for k in (1, 2, 3)},
                 **{("chain", f"m{k}", "joint"): "Mesh" for k in (1, 2, 3)},
                 **{("chain", f"m{k}", f"bellows{i}"): "Mesh" for k in (1, 2, 3)
                    for i in (1, 2, 3)}}

# Reads the type of the object at each path without creating nodes (scene_tree.find would).
OBJECT_TYPES_JS = """(paths) => paths.map((path) => {
    let node = viewer.scene_tree.children["meshcat"];
    for (const name of path) {
        if (node === undefined) { return null; }
        node = node.children[name];
    }
    if (node === undefined) { return null; }
    const drawn = node.children["<object>"];
    return drawn === undefined ? node.object.type : drawn.object.type;
})"""

# At animation time t [s]: the hex colour of one bellows and the number of visible trail pieces.
AT_TIME_JS = """([t, module, bellows]) => {
    viewer.animator.pause();
    viewer.animator.seek(t);
    const scene = viewer.scene_tree.children["meshcat"];
    const mesh = scene.children["chain"].children["m" + module]
        .children["bellows" + bellows].children["<object>"].object;
    const pieces = Object.values(scene.children["trail"].children);
    return [mesh.material.color.getHexString(),
            pieces.filter((piece) => piece.object.visible).length, pieces.length];
}"""


@dataclass(frozen=True)
class PageReport:
    """What a page logged while it loaded.

    Attributes:
        errors: Console errors and uncaught exceptions.
        failed_requests: ``(status, url)`` of every HTTP response >= 400.
    """

    errors: tuple[str, ...]
    failed_requests: tuple[tuple[int, str], ...]


@dataclass(frozen=True)
class RecordedDemo:
    """The first two demo goals, viewed live and recorded."""

    viewer: ChainViewer
    recording: Path


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> Iterator[RecordedDemo]:
    config = default_config()
    viewer = ChainViewer(build_chain(config).model, record=True)
    chain = Chain(config, viewer=viewer)
    try:
        with chain:
            run_demo(chain, goals=demo_goals(chain)[:2], timeout_s=6.0)
            chain.viewer = None  # keep serving the scene for the live page
        recording = viewer.save_html(tmp_path_factory.mktemp("rec") / "demo.html")
        yield RecordedDemo(viewer, recording)
    finally:
        viewer.close()
    assert viewer.server_pid is None


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    with playwright_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield b
        b.close()


def open_page(browser, url: str, settle_ms: int = 2500):  # noqa: ANN001, ANN201
    """The loaded page and what it logged while loading."""
    page = browser.new_page(viewport={"width": 800, "height": 600})
    errors: list[str] = []
    failed: list[tuple[int, str]] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda exc: errors.append(f"uncaught: {exc}"))
    page.on("response", lambda r: failed.append((r.status, r.url)) if r.status >= 400 else None)
    page.goto(url)
    page.wait_for_function("() => typeof viewer !== 'undefined'")
    page.wait_for_timeout(settle_ms)
    return page, PageReport(tuple(errors), tuple(failed))


def without_favicon(report: PageReport) -> PageReport:
    """meshcat's server has no favicon route; a browser asks for one on its own."""
    failed = tuple(f for f in report.failed_requests if not f[1].endswith("/favicon.ico"))
    errors = tuple(e for e in report.errors
                   if not (e.startswith("Failed to load resource") and len(failed) == 0))
    return PageReport(errors, failed)


def chain_extent(png: bytes) -> tuple[float, float]:
    """Fraction of the central columns that differ from their row's background, and the
    fraction of the picture's height those pixels span."""
    import io

    from PIL import Image

    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    background = np.median(rgb, axis=1, keepdims=True)
    foreground = np.abs(rgb - background).sum(axis=2) > 80
    h, w = foreground.shape
    centre = foreground[:, int(0.35 * w):int(0.65 * w)]
    rows = np.flatnonzero(centre.mean(axis=1) > 0.05)
    span = (rows[-1] - rows[0]) / h if rows.size else 0.0
    return float(centre.mean()), float(span)


def test_live_page_has_no_errors_and_holds_the_chain(demo: RecordedDemo, browser) -> None:
    page, report = open_page(browser, demo.viewer.url)
    try:
        types = page.evaluate(OBJECT_TYPES_JS, [list(p) for p in CHAIN_OBJECTS])
        fraction, span = chain_extent(page.screenshot())
    finally:
        page.close()
    assert without_favicon(report) == PageReport((), ())
    assert dict(zip(CHAIN_OBJECTS, types, strict=True)) == CHAIN_OBJECTS
    assert fraction > 0.1 and span > 0.5  # the camera frames the chain


def test_recording_animates_colour_and_trail_without_errors(demo: RecordedDemo,
                                                             browser) -> None:
    viewer = demo.viewer
    pressures = viewer.recorded_pressures_bar          # (frames, modules, bellows)
    # The bellows and two frames whose pressures differ most.
    spread = pressures.max(axis=0) - pressures.min(axis=0)
    module, bellows = np.unravel_index(np.argmax(spread), spread.shape)
    f1 = int(np.argmin(pressures[:, module, bellows]))
    f2 = int(np.argmax(pressures[:, module, bellows]))
    early, late = sorted((f1, f2))
    limit = viewer.geometries[module].profile.pressure_max_bar
    page, report = open_page(browser, demo.recording.resolve().as_uri())
    try:
        types = page.evaluate(OBJECT_TYPES_JS, [list(p) for p in CHAIN_OBJECTS])
        fps = viewer.frame_rate_hz
        at = [page.evaluate(AT_TIME_JS, [f / fps, int(module) + 1, int(bellows) + 1])
              for f in (early, late, viewer.frames_recorded - 1)]
    finally:
        page.close()
    assert report == PageReport((), ())
    assert dict(zip(CHAIN_OBJECTS, types, strict=True)) == CHAIN_OBJECTS
    assert spread[module, bellows] > 0.5
    for (colour, _, _), frame in zip(at, (early, late), strict=False):
        wanted = np.array(pressure_colour(pressures[frame, module, bellows], limit)) * 255
        got = np.frombuffer(bytes.fromhex(colour), dtype=np.uint8).astype(float)
        assert np.abs(got - wanted).max() <= 1.0, (colour, wanted)
    assert at[0][0] != at[1][0]
    # The trail grows: one piece every TRAIL_PIECE_FRAMES frames, all shown at the end.
    visible = [v for _, v, _ in at]
    assert visible[0] < visible[1] <= visible[2] == at[2][2] == viewer.trail_pieces
    assert abs(visible[1] - late // TRAIL_PIECE_FRAMES) <= 1
