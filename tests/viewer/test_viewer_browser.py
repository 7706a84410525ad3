"""A coopsearch recording in rerun's web viewer, in headless Chromium: the map is on screen.

Chromium is Debian's (``apt-get install chromium``), driven by Playwright with that
executable (Playwright's own browser builds are never downloaded). WebGL renders in software
(SwiftShader). Without Chromium or Playwright the test is skipped, saying which, except with
``CI=true``, where that is a failure.

The test waits for what it checks: it takes screenshots until the recording's field is drawn,
within a bounded time. "Drawn" is :func:`field_drawn`, which a blank page fails (checked in the
same test) and a picture of the field passes (:func:`test_the_check_tells_a_field_from_a_blank_page`).
"""

from __future__ import annotations

import io
import os
import shutil
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib import image

from coordinator.viewer.launch import LOOPBACK, Renderer, WebViewer

CHROMIUM = os.environ.get("COOPSEARCH_TEST_CHROMIUM", "/usr/bin/chromium")
#: Chromium as root, headless, software WebGL, nothing fetched but the page.
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--use-gl=angle", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader"]
#: How long the viewer gets to draw the recording (it compiles its shaders in software first).
RENDER_TIMEOUT_S = 45.0
#: At least this many distinct colours (a blank or single-colour page has a handful).
MIN_COLOURS = 64


def _rgb(png: bytes) -> np.ndarray:
    """A PNG's pixels as an (H, W, 3) uint8 array."""
    pixels = image.imread(io.BytesIO(png), format="png")
    if pixels.dtype != np.uint8:
        pixels = np.round(pixels * 255).astype(np.uint8)
    return pixels[..., :3]


def field_drawn(rgb: np.ndarray) -> str | None:
    """Why the screenshot does not show a coopsearch lattice map, or None if it does: the field's
    opportunities (blue) and hazards (red) each cover a part of the picture (the UAVs' colours,
    orange and purple among them, count as neither)."""
    r, g, b = (rgb[..., i].astype(np.int16) for i in range(3))
    blue = float(np.mean((b - r > 60) & (b - g > 30) & (np.abs(r - g) < 80)))
    red = float(np.mean((r - g > 50) & (r - b > 50) & (np.abs(g - b) < 40)))
    if blue < 0.005 or red < 0.002:
        return f"blue {blue:.2%} and red {red:.2%} of the pixels: no field drawn"
    return None


@pytest.mark.unit
def test_the_check_tells_a_field_from_a_blank_page() -> None:
    from agent.recording import field_image

    white = np.full((400, 640, 3), 255, np.uint8)
    assert field_drawn(white) is not None
    field = np.random.default_rng(0).choice([-1.0, 0.0, 0.0, 1.0], size=(25, 18))
    picture = white.copy()
    picture[50:300, 100:280] = np.kron(field_image(field), np.ones((10, 10, 1), np.uint8))
    assert field_drawn(picture) is None
    only_blue = picture.copy()
    only_blue[np.all(only_blue == field_image(np.array([[-1.0]]))[0, 0], axis=-1)] = 255
    assert field_drawn(only_blue) is not None, "hazards are part of the field"


def _unavailable(reason: str) -> None:
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"browser tests cannot run on CI: {reason}", pytrace=False)
    pytest.skip(reason)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """Headless Debian Chromium under Playwright; skip (fail on CI) without either."""
    if shutil.which(CHROMIUM) is None:
        _unavailable(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _unavailable("Playwright is not installed (pip install -e '.[test]')")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


def _local_only(route: Any) -> None:
    """Let the page reach 127.0.0.1 only (it also asks a font server, which tests do without)."""
    if route.request.url.startswith(f"http://{LOOPBACK}:"):
        route.continue_()
    else:
        route.abort()


@pytest.mark.processes
@pytest.mark.browser
def test_the_web_viewer_opens_a_coopsearch_recording_on_its_map(browser: Any, tmp_path: Path) -> None:
    from coordinator.cli import main

    rrd = tmp_path / "simulate.rrd"
    assert main(["simulate", str(Path(__file__).resolve().parents[2] / "examples" / "scenario.toml"),
                 "--record", str(rrd), "--json"]) == 0
    context = browser.new_context(viewport={"width": 1024, "height": 640})
    try:
        page = context.new_page()
        page.route("**/*", _local_only)
        page.set_content("<html><body style='margin:0;background:#fff'></body></html>")
        assert field_drawn(_rgb(page.screenshot())) is not None  # the same check fails on a blank page
        with WebViewer(rrd, renderer=Renderer.WEBGL) as viewer:
            page.goto(viewer.url)
            shot = _rgb(page.screenshot())
            deadline = time.monotonic() + RENDER_TIMEOUT_S
            while field_drawn(shot) is not None and time.monotonic() < deadline:
                shot = _rgb(page.screenshot())
        saved = tmp_path / "coopsearch.png"
        image.imsave(saved, shot)
        # The blueprint opens the map without a click: the field is on screen.
        assert field_drawn(shot) is None, f"{saved}: {field_drawn(shot)}"
        packed = shot.reshape(-1, 3).astype(np.uint32) @ np.array([1 << 16, 1 << 8, 1], np.uint32)
        assert len(np.unique(packed)) >= MIN_COLOURS
    finally:
        context.close()
