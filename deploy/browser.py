"""A headless browser on Rerun's web viewer: a viewer URL in; screenshots, timings and time moves out.

Used by tests/integration/test_browser_view.py and scripts/screenshot.py. The viewer draws
everything into one canvas (egui), so there is no DOM text to query: it is judged from
screenshots, over a region of the viewport given as fractions ``(x0, y0, x1, y1)``.

Headless Chromium has no GPU here: the viewer runs on WebGL over SwiftShader (software GL), which
needs ``?renderer=webgl`` (WebGPU gives a white page) and the launch flags below. A frame of the
1280x800 viewer costs seconds of CPU on 2 cores, so every wait is bounded and polled by screenshot.
"""

from __future__ import annotations

import importlib.util
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit, urlunsplit

import cv2
import numpy as np

CHROMIUM = "/usr/bin/chromium"
"""Debian's chromium package (scripts/setup.sh test installs it); Playwright's own builds are not used."""

SWIFTSHADER_ARGS = ("--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist")
"""Software WebGL for a machine without a GPU."""

# The viewer logs at debug level every frame (shader compiles, egui passes); each console call
# is forwarded to Playwright's driver, which took a third of a core of 2 here. Dropped in the page.
_QUIET_CONSOLE = "for (const k of ['debug', 'log', 'info', 'trace']) console[k] = () => {};"

Region = tuple[float, float, float, float]
"""Part of the viewport, fractions of its width and height: (x0, y0, x1, y1)."""

# "Not blank", measured over the region on 1280x800 screenshots of Rerun 0.41 (std, colours,
# coverage; definitions in RegionStats):
#   the welcome page (the viewer without a recording)          31.7     63    0.04
#   a recording's first frames, side panels only               19.6   ~100    0.02
#   a grid of plots and labels (no blueprint yet)              32-35  114-286 0.06-0.08
#   the dressing scene (meshes on the ground plane)            59-63  335-460 0.20-0.22
#   images in the region (the default layout, before the blueprint arrives)  61-91 330-1040 0.15-0.41
# std alone does not separate text from a scene; a scene must pass all three thresholds, set
# between the plots and the scene.
MIN_STD = 25.0
"""Pixel standard deviation over the region (grey levels 0-255) a scene must exceed."""
MIN_COLOURS = 200
"""Distinct colours (each channel quantised to 32 levels) a scene must exceed."""
MIN_COVERAGE = 0.12
"""Fraction of the region's pixels away from its background a scene must exceed."""
BACKGROUND_TOLERANCE = 24
"""A pixel belongs to the background when no channel differs from the background's mean by more (0-255)."""

PARK = (0.27, 0.012)
"""Where the pointer rests (fractions): the top bar between the rasterizer warning and the arrows."""

# The time panel as the logger's blueprint leaves it (collapsed to one row at the bottom), in a
# 1280x800 viewport, measured from Rerun 0.41 screenshots. Home/End do nothing in 0.41's web
# viewer (the seek_to_start/seek_to_end commands have no key there); a click on the strip moves
# the cursor, and ArrowLeft/ArrowRight step it (0.1 s of a duration timeline).
TIME_STRIP = (0.229, 0.8375, 0.9825)
"""The collapsed time panel's timeline strip: (x of its start, x of its end, y), fractions of the viewport."""
PLAY_BUTTON = (0.021, 0.9825)
"""Centre of the play/pause button (blue while playing), fractions of the viewport."""
KEY_PLAY_PAUSE = "Space"


def missing() -> str | None:
    """What is missing to drive the browser, as one line with the fix; None when nothing is."""
    if importlib.util.find_spec("playwright") is None:
        return "the Python package playwright is not installed (scripts/setup.sh test, or pip install playwright==1.66.0)"
    if not Path(CHROMIUM).is_file():
        return f"no chromium at {CHROMIUM} (apt-get install chromium, or scripts/setup.sh test as root)"
    return None


def webgl_url(url: str) -> str:
    """``url`` with ``renderer=webgl`` added to its query (headless Chromium has no WebGPU)."""
    parts = urlsplit(url)
    query = "&".join(q for q in (parts.query, "renderer=webgl") if q)
    return urlunsplit(parts._replace(query=query))


@dataclass
class Viewer:
    """An open viewer page; times are ``time.monotonic()`` seconds."""

    page: object
    """The Playwright page."""
    navigated_at: float
    """When navigation to the viewer URL started."""
    viewport: tuple[int, int]
    shot_timeout_s: float = 90.0

    def since(self, t: float | None = None) -> float:
        """Seconds from navigation to ``t`` (default: now)."""
        return (time.monotonic() if t is None else t) - self.navigated_at

    def goto(self, url: str) -> None:
        """Navigate this page to another viewer URL (``renderer=webgl`` added); times restart from here."""
        self.navigated_at = time.monotonic()
        self.page.goto(webgl_url(url), wait_until="load")
        self.park_mouse()

    def screenshot(self) -> np.ndarray:
        """The viewport as a BGR image (H, W, 3), uint8. Waits for a fresh frame (seconds here)."""
        png = self.page.screenshot(timeout=self.shot_timeout_s * 1000)
        return decode_png(png)

    def park_mouse(self) -> None:
        """Move the pointer to an empty part of the top bar, where it raises no tooltip and highlights nothing."""
        w, _ = self.viewport
        self.page.mouse.move(w * PARK[0], self.viewport[1] * PARK[1])

    def press(self, key: str) -> None:
        """One key to the viewer (egui reads keys from its canvas: a click on the empty top bar focuses it)."""
        w, h = self.viewport
        self.page.mouse.click(w * PARK[0], h * PARK[1])
        self.page.keyboard.press(key)


def decode_png(png: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError("screenshot is not a PNG")
    return img


@contextmanager
def open_viewer(url: str, *, viewport: tuple[int, int] = (1280, 800), executable: str = CHROMIUM,
                shot_timeout_s: float = 90.0) -> Iterator[Viewer]:
    """Headless Chromium on ``url`` (``renderer=webgl`` added); closed on exit."""
    from playwright.sync_api import sync_playwright  # optional: only the test extra installs it

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=executable, args=list(SWIFTSHADER_ARGS))
        try:
            page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})
            page.add_init_script(_QUIET_CONSOLE)
            viewer = Viewer(page, time.monotonic(), viewport, shot_timeout_s)
            viewer.goto(url)
            yield viewer
        finally:
            browser.close()


def crop(img: np.ndarray, region: Region) -> np.ndarray:
    h, w = img.shape[:2]
    x0, y0, x1, y1 = region
    return img[int(y0 * h):int(y1 * h), int(x0 * w):int(x1 * w)]


@dataclass(frozen=True)
class RegionStats:
    std: float
    """Pixel standard deviation over the region, grey levels 0-255."""
    colours: int
    """Distinct colours with each channel quantised to 32 levels (antialiasing noise merged)."""
    coverage: float
    """Fraction of pixels away from the background (the most common quantised colour) by > BACKGROUND_TOLERANCE."""

    @property
    def scene(self) -> bool:
        """Something is drawn: all three above their thresholds (MIN_STD, MIN_COLOURS, MIN_COVERAGE)."""
        return self.std > MIN_STD and self.colours > MIN_COLOURS and self.coverage > MIN_COVERAGE


def region_stats(img: np.ndarray, region: Region) -> RegionStats:
    part = crop(img, region).reshape(-1, 3).astype(np.int32)
    q = part >> 3
    codes = (q[:, 0] << 10) | (q[:, 1] << 5) | q[:, 2]
    values, counts = np.unique(codes, return_counts=True)
    background = part[codes == values[counts.argmax()]].mean(axis=0)
    away = np.abs(part - background).max(axis=1) > BACKGROUND_TOLERANCE
    return RegionStats(std=float(part.std()), colours=int(values.size), coverage=float(away.mean()))


def region_difference(a: np.ndarray, b: np.ndarray, region: Region | None = None) -> float:
    """Mean absolute difference of two screenshots over ``region`` (whole image if None), grey levels 0-255."""
    if region is not None:
        a, b = crop(a, region), crop(b, region)
    if a.shape != b.shape:
        raise ValueError(f"screenshots differ in size: {a.shape} vs {b.shape}")
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16)).mean())


BOOTED_STD = 10.0
"""Whole-viewport pixel std (grey levels) above which the viewer's UI is drawn: its loading screens are one flat colour."""


def wait_booted(viewer: Viewer, timeout_s: float) -> tuple[float, np.ndarray]:
    """Poll screenshots until the viewer's UI is drawn (past the flat loading screen); (seconds since navigation, shot)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        img = viewer.screenshot()
        if float(img.std()) > BOOTED_STD:
            return viewer.since(), img
        time.sleep(0.2)
    raise TimeoutError(f"viewer not drawn after {timeout_s} s")


def wait_for_scene(viewer: Viewer, region: Region, timeout_s: float) -> tuple[float, np.ndarray]:
    """Poll screenshots until ``region`` shows a scene; (seconds since navigation, that screenshot).

    Raises TimeoutError with the last region's numbers when it stays blank.
    """
    deadline = time.monotonic() + timeout_s
    stats = None
    while time.monotonic() < deadline:
        img = viewer.screenshot()
        stats = region_stats(img, region)
        if stats.scene:
            return viewer.since(), img
        time.sleep(0.2)
    raise TimeoutError(f"region {region} still blank after {timeout_s} s (last: {stats})")


def wait_settled(viewer: Viewer, timeout_s: float, *, tolerance: float = 0.05, shots: int = 2) -> tuple[float, np.ndarray]:
    """Poll screenshots until ``shots`` successive ones differ by < ``tolerance`` (whole viewport).

    Meant while paused: once the viewer has ingested everything it has, nothing on screen moves
    (plots stop growing, the time panel's data marks stop appearing). Returns (seconds since
    navigation of the first of the still screenshots, the last screenshot).
    """
    deadline = time.monotonic() + timeout_s
    prev = viewer.screenshot()
    still_since, still = None, 0
    while time.monotonic() < deadline:
        t = viewer.since()
        img = viewer.screenshot()
        if region_difference(prev, img) < tolerance:
            still += 1
            still_since = t if still_since is None else still_since
            if still >= shots:
                return still_since, img
        else:
            still, still_since = 0, None
        prev = img
    raise TimeoutError(f"screen still changing after {timeout_s} s")


def playing(img: np.ndarray) -> bool:
    """Whether the play button is lit (egui's selection blue) in this screenshot."""
    h, w = img.shape[:2]
    x, y = int(PLAY_BUTTON[0] * w), int(PLAY_BUTTON[1] * h)
    b, g, r = (int(c) for c in img[y - 3:y + 4, x - 3:x + 4].reshape(-1, 3).mean(0))
    return b > 150 and b - r > 60


def pause(viewer: Viewer) -> np.ndarray:
    """Stop playback (Space, when the play button is lit); the screenshot after."""
    img = viewer.screenshot()
    if playing(img):
        viewer.press(KEY_PLAY_PAUSE)
        img = viewer.screenshot()
    return img


def show_time(viewer: Viewer, fraction: float) -> np.ndarray:
    """Pause, then click the timeline strip at ``fraction`` (0: first data, 1: last); the screenshot after.

    The strip spans the data loaded so far, so call it once the recording is in (``wait_settled``).
    """
    pause(viewer)
    w, h = viewer.viewport
    x0, x1, y = TIME_STRIP
    f = min(max(fraction, 0.0), 1.0)
    viewer.page.mouse.click(w * (x0 + f * (x1 - x0)), h * y)
    viewer.park_mouse()
    return viewer.screenshot()
