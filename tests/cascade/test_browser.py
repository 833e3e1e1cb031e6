"""Headless Chromium renders the demo's MeshCat page and its recorded static HTML.

A screenshot "shows the chain" when the middle of the picture, where the camera looks at
the chain, has many pixels that differ from the background of their row (the background
is a vertical gradient), and clearly more than the same page with the chain deleted.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pneutrunk.cascade.config import default_config
from pneutrunk.cascade.demo import demo_goals, run_demo
from pneutrunk.cascade.runtime.runtime import Chain
from pneutrunk.cascade.viewer import ChainViewer

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None,
                                reason="chromium is not installed (CI installs Debian's)")


def screenshot(url: str, out: Path, profile: Path) -> np.ndarray:
    """Render ``url`` headless (WebGL on SwiftShader) and return the RGB pixels."""
    from PIL import Image

    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking",
           "--disable-component-update", "--disable-sync", f"--user-data-dir={profile}",
           "--window-size=800,600", "--virtual-time-budget=6000", f"--screenshot={out}", url]
    subprocess.run(cmd, check=True, capture_output=True, timeout=90)
    return np.asarray(Image.open(out).convert("RGB")).astype(int)


def chain_pixels(rgb: np.ndarray) -> float:
    """Fraction of the central region that differs from its row's background."""
    background = np.median(rgb, axis=1, keepdims=True)
    foreground = np.abs(rgb - background).sum(axis=2) > 80
    h, w = foreground.shape
    return float(foreground[int(0.1 * h):int(0.9 * h), int(0.3 * w):int(0.7 * w)].mean())


def test_demo_page_and_its_recording_render_the_chain(tmp_path) -> None:
    from pneutrunk.cascade.model import build_chain

    config = default_config()
    viewer = ChainViewer(build_chain(config).model, record=True)
    chain = Chain(config, viewer=viewer)
    try:
        chain.start()
        run_demo(chain, goals=demo_goals(chain)[:2], timeout_s=6.0)
        live = chain_pixels(screenshot(viewer.url, tmp_path / "live.png", tmp_path / "p1"))
        recording = viewer.save_html(tmp_path / "demo.html")
        recorded = chain_pixels(screenshot(recording.resolve().as_uri(),
                                           tmp_path / "rec.png", tmp_path / "p2"))
        viewer.vis["chain"].delete()
        viewer.vis["goal"].delete()
        viewer.vis["trail"].delete()
        empty = chain_pixels(screenshot(viewer.url, tmp_path / "empty.png", tmp_path / "p3"))
    finally:
        chain.close()  # stops the meshcat server too
    assert viewer.server_pid is None
    assert live > 0.03 and recorded > 0.03
    assert live > 3 * empty and recorded > 3 * empty
