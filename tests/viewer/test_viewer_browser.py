"""A recording in rerun's web viewer, in headless Chromium: the screenshot shows the recording.

Chromium is Debian's (``apt-get install chromium``), driven by Playwright with that
executable (Playwright's own browser builds are never downloaded). WebGL renders in software
(SwiftShader). Without Chromium or Playwright the test is skipped, saying which, except with
``CI=true``, where that is a failure.

The test waits for what it checks: it takes screenshots until the three points the recording
logs (pure red, green, blue) are drawn, within a bounded time. "Not blank" is then judged on
the last screenshot by :func:`blank_reason`, which a blank page and the viewer's loading
screen fail.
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
from _recording import POINT_COLOURS
from matplotlib import image
from scipy import ndimage

from coordinator.viewer.launch import LOOPBACK, Renderer, WebViewer

CHROMIUM = os.environ.get("COOPSEARCH_TEST_CHROMIUM", "/usr/bin/chromium")
#: Chromium as root, headless, software WebGL, nothing fetched but the page.
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--use-gl=angle", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader"]
VIEWPORT = {"width": 640, "height": 400}
#: How long the viewer gets to draw the recording (it compiles its shaders in software first).
RENDER_TIMEOUT_S = 45.0

#: At least this many distinct colours (a blank or single-colour page has a handful).
MIN_COLOURS = 64
#: At least this fraction of pixels differs from the most common colour (the background).
MIN_FOREGROUND = 0.05
#: Each logged point is a blob of its colour covering at least this fraction of the pixels...
MIN_POINT_FRACTION = 0.002
#: ... and at least this fraction of its bounding box (a disc fills 79 %).
MIN_POINT_FILL = 0.5
#: A pixel is of a point's colour when that channel is at least this (the disc is shaded) ...
DOMINANT_MIN = 100
#: ... and the other two at most this.
OTHERS_MAX = 60


def _rgb(png: bytes) -> np.ndarray:
    """A PNG's pixels as an (H, W, 3) uint8 array."""
    pixels = image.imread(io.BytesIO(png), format="png")
    if pixels.dtype != np.uint8:
        pixels = np.round(pixels * 255).astype(np.uint8)
    return pixels[..., :3]


def _blob(mask: np.ndarray) -> bool:
    """Whether ``mask``'s largest connected part is big and compact enough to be a drawn point."""
    labels, n = ndimage.label(mask)
    if n == 0:
        return False
    sizes = np.bincount(labels.ravel())[1:]
    size = int(sizes.max())
    ys, xs = np.nonzero(labels == int(sizes.argmax()) + 1)
    box = (int(np.ptp(ys)) + 1) * (int(np.ptp(xs)) + 1)
    return size >= MIN_POINT_FRACTION * mask.size and size / box >= MIN_POINT_FILL


def points_drawn(rgb: np.ndarray) -> bool:
    """Whether each of the recording's points (pure red, green, blue) is drawn as a blob of its colour."""
    for colour in POINT_COLOURS:
        channel = int(np.argmax(colour))
        others = [c for c in range(3) if c != channel]
        mask = (rgb[..., channel] >= DOMINANT_MIN) & np.all(rgb[..., others] <= OTHERS_MAX, axis=-1)
        if not _blob(mask):
            return False
    return True


def blank_reason(rgb: np.ndarray) -> str | None:
    """Why the picture is blank (or not the recording), or None if it shows the recording."""
    packed = rgb.reshape(-1, 3).astype(np.uint32) @ np.array([1 << 16, 1 << 8, 1], np.uint32)
    colours, counts = np.unique(packed, return_counts=True)
    if len(colours) < MIN_COLOURS:
        return f"{len(colours)} distinct colours (< {MIN_COLOURS})"
    foreground = 1.0 - counts.max() / len(packed)
    if foreground < MIN_FOREGROUND:
        return f"{foreground:.1%} of the pixels differ from the background (< {MIN_FOREGROUND:.0%})"
    if not points_drawn(rgb):
        return "the recording's red, green and blue points are not all drawn"
    return None


@pytest.mark.unit
def test_the_check_tells_a_picture_from_a_blank_one() -> None:
    white = np.full((500, 800, 3), 255, np.uint8)
    assert blank_reason(white) is not None
    noise = np.random.default_rng(0).integers(0, 256, (500, 800, 3), dtype=np.uint8)
    assert blank_reason(noise) is not None  # many colours, but not the recording's points
    drawn = white.copy()
    drawn[:, :300] = noise[:, :300]
    for i, colour in enumerate(POINT_COLOURS):
        drawn[100:140, 400 + 60 * i:440 + 60 * i] = colour
    assert blank_reason(drawn) is None
    one_missing = drawn.copy()
    one_missing[100:140, 520:560] = 255
    assert blank_reason(one_missing) is not None
    scattered = drawn.copy()
    scattered[100:140, 400:440] = 255
    scattered[::3, 300::3] = POINT_COLOURS[0]  # more red pixels than a point has, but apart
    assert blank_reason(scattered) is not None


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
def test_the_web_viewer_shows_the_recording(recording: Path, browser: Any, tmp_path: Path) -> None:
    context = browser.new_context(viewport=VIEWPORT)
    try:
        page = context.new_page()
        page.route("**/*", _local_only)

        page.set_content("<html><body style='margin:0;background:#fff'></body></html>")
        blank = _rgb(page.screenshot())
        assert blank_reason(blank) is not None  # the same check fails on a blank page

        with WebViewer(recording, renderer=Renderer.WEBGL) as viewer:
            page.goto(viewer.url)
            first = _rgb(page.screenshot())
            shot = first
            deadline = time.monotonic() + RENDER_TIMEOUT_S
            while not points_drawn(shot) and time.monotonic() < deadline:
                shot = _rgb(page.screenshot())
        saved = tmp_path / "viewer.png"
        image.imsave(saved, shot)
        reason = blank_reason(shot)
        assert reason is None, f"the web viewer's screenshot ({saved}) is blank: {reason}"
        if not points_drawn(first):  # the loading screen, as it is unless the viewer drew at once
            assert blank_reason(first) is not None
    finally:
        context.close()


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
