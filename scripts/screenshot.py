#!/usr/bin/env python3
"""A Rerun recording in; a PNG of it in Rerun's web viewer (headless Chromium) and its timings out.

    scripts/screenshot.py FILE.rrd --out docs/view.png [--time-fraction 0.6]

Serves the file (deploy/view.py), opens it headless (deploy/browser.py), waits for the 3D view to
show a scene, waits (bounded) for the screen to settle while paused, moves the time cursor to
``--time-fraction`` of the timeline (a click on the collapsed time panel's strip), writes the PNG
and prints: first frame (s after navigation), file sent (the last byte left the file server) and
settled (the screen stopped changing). Exit status 2 for bad input or a missing browser.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

from common.testing import free_port  # noqa: E402
from deploy import browser  # noqa: E402
from deploy.view import ViewError, serve_recording  # noqa: E402

SCENE_REGION: browser.Region = (0.05, 0.10, 0.45, 0.65)
"""The 3D view in the logger's layout (as in tests/integration/test_browser_view.py)."""


@dataclass(frozen=True)
class ScreenshotArgs:
    """Screenshot a Rerun recording in Rerun's web viewer, headless."""

    file: tyro.conf.Positional[Path]
    """The recording (.rrd)."""
    out: Path = Path("docs/view.png")
    """Where to write the PNG."""
    time_fraction: float | None = None
    """Move the time cursor here first (0: start of the timeline, 1: end); default: where playback is."""
    viewport: tuple[int, int] = (1280, 800)
    """Browser viewport, pixels (the layout constants in deploy/browser.py are for 1280x800)."""
    timeout_s: float = 180.0
    """Longest wait for the scene, seconds."""
    settle_s: float = 60.0
    """Longest wait for the screen to stop changing, seconds (then the shot is taken anyway)."""
    wait_scene_s: float | None = None
    """Wait this long for the scene test instead, then go on (a scene of few colours, like the walking robot's
    boxes, never passes the dressing scene's thresholds); default: fail after --timeout-s."""


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(ScreenshotArgs, args=argv, prog="scripts/screenshot.py", config=(tyro.conf.OmitArgPrefixes,))
    why = browser.missing()
    if why:
        print(f"screenshot: {why}", file=sys.stderr)
        return 2
    try:
        view = serve_recording(args.file, web_port=free_port())
    except ViewError as exc:
        print(f"screenshot: {exc}", file=sys.stderr)
        return 2
    with view, browser.open_viewer(view.url, viewport=args.viewport) as viewer:
        try:
            first_s, img = browser.wait_for_scene(viewer, SCENE_REGION, args.wait_scene_s or args.timeout_s)
        except TimeoutError as exc:
            if args.wait_scene_s is None:
                print(f"screenshot: {exc}", file=sys.stderr)
                return 1
            first_s = viewer.since()
        browser.pause(viewer)
        try:
            settled_s, img = browser.wait_settled(viewer, args.settle_s)
        except TimeoutError:
            settled_s = None
        if args.time_fraction is not None:
            img = browser.show_time(viewer, args.time_fraction)
        sent_at = view.stats.complete_at
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), img)
    sent = f"{viewer.since(sent_at):.1f} s" if sent_at is not None else "not complete"
    settled = f"{settled_s:.1f} s" if settled_s is not None else f"not within {args.settle_s:.0f} s"
    print(f"wrote {args.out}: first frame {first_s:.1f} s, file sent {sent}, settled {settled} (after navigation)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
