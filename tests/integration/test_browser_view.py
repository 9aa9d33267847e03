"""A recorded episode in Rerun's web viewer, in a real headless browser: the page fetched the whole
recording, the 3D view shows a scene (unlike the empty viewer), and it changes with the time cursor.

A real system (router, logger, simulator as processes, ``valet launch``) records a short rendered
demonstration; deploy/view.py serves it; deploy/browser.py drives headless Chromium over it. The
viewer draws into one canvas, so everything is judged from screenshots of SCENE_REGION. Timings
are printed (``-s`` shows them), not asserted: they belong in benchmarks.
"""

from __future__ import annotations

import subprocess
import sys
import time

import cv2
import pytest

from common.testing import free_port
from common.transport import loopback
from deploy import browser
from deploy.view import serve_recording

SCENE_REGION: browser.Region = (0.05, 0.10, 0.45, 0.65)
"""The 3D view: left part of a 1280x800 viewport, below the top bar and tab row, above the time panel."""
MIN_TIME_CHANGE = 0.5
"""Mean absolute difference (grey levels) SCENE_REGION must show between the episode's start and end."""
EPISODE_S = 1.0
"""Simulated seconds of the demonstration (the arms reach most of the way to the first keyframe)."""
SCENE_TIMEOUT_S = 150.0
SETTLE_TIMEOUT_S = 10.0
"""Bound on the settle check, whose time is printed: the viewer ingests a 1 MB recording in about a minute on 2 busy
cores, so the check mostly runs out; the screenshots after it show the scene whether or not it settled."""


def _system(tmp, port: int) -> str:
    out = tmp / "out" / "recordings"
    return f"""[system]
name = "browser-view"
duration_s = 120.0
stop_on = "simulator/*/episode"
ready_timeout_s = 90.0

[router]
listen = ["{loopback(port)}"]

[services.logger]
replicas = 1
[services.logger.config]
output_dir = "{out}"
rrd = true

[services.simulator]
instance_prefix = "sim"
replicas = 1
[services.simulator.config]
demo_on_start = true
camera_hz = 5.0
demo_params = ["episode_s={EPISODE_S}"]
"""


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A finished episode's .rrd, recorded by a launched system (skips at once without a browser)."""
    why = browser.missing()
    if why:
        pytest.skip(f"browser test: {why}")
    tmp = tmp_path_factory.mktemp("browser-view")
    system = tmp / "system.toml"
    system.write_text(_system(tmp, free_port()))
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "deploy.cli", "launch", str(system), "--table", "False"], cwd=tmp,
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stdout + r.stderr
    rrds = sorted((tmp / "out" / "recordings").glob("*.rrd"))
    assert len(rrds) == 1, r.stdout + r.stderr
    print(f"\nrecorded {rrds[0].name} ({rrds[0].stat().st_size / 1e6:.1f} MB) in {time.monotonic() - t0:.1f} s")
    return rrds[0]


def test_recording_in_headless_browser(recording, tmp_path):
    web_port = free_port()
    with serve_recording(recording, web_port=web_port) as view, browser.open_viewer(view.url) as viewer:
        first_s, scene = browser.wait_for_scene(viewer, SCENE_REGION, SCENE_TIMEOUT_S)
        stats = view.stats
        assert stats.complete and stats.bytes_sent >= stats.size, stats  # the page fetched the whole file
        loaded_s = viewer.since(stats.complete_at)
        browser.pause(viewer)
        try:
            settled_s, _ = browser.wait_settled(viewer, SETTLE_TIMEOUT_S)
        except TimeoutError:
            settled_s = None  # still ingesting: printed, not failed (timings are not asserted)
        start = browser.show_time(viewer, 0.0)
        end = browser.show_time(viewer, 1.0)
        # the empty viewer, for comparison: the same page with no recording (the welcome page)
        viewer.goto(f"http://127.0.0.1:{web_port}/")
        browser.wait_booted(viewer, 30.0)
        _, empty = browser.wait_settled(viewer, 30.0, shots=1)
    for name, img in (("scene", scene), ("start", start), ("end", end), ("empty", empty)):
        cv2.imwrite(str(tmp_path / f"{name}.png"), img)
    print(f"browser view: first frame {first_s:.1f} s, file sent {loaded_s:.1f} s, "
          f"settled {'%.1f s' % settled_s if settled_s is not None else f'not within {SETTLE_TIMEOUT_S:.0f} s'} "
          f"after navigation; screenshots in {tmp_path}")

    got, blank = browser.region_stats(scene, SCENE_REGION), browser.region_stats(empty, SCENE_REGION)
    assert got.scene, got
    assert not blank.scene, blank
    assert browser.region_difference(scene, empty, SCENE_REGION) > 5.0
    assert browser.region_stats(start, SCENE_REGION).scene and browser.region_stats(end, SCENE_REGION).scene
    moved = browser.region_difference(start, end, SCENE_REGION)
    assert moved > MIN_TIME_CHANGE, f"the 3D view did not change between the episode's start and end ({moved:.2f})"
