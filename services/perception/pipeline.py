"""The depth pipeline of one camera: RGB-D frames in -> the T-shirt's mask, track box, point cloud and ESF/VFH out.

Koganti et al., IROS 2015, section III-C: a hue histogram of the T-shirt is back-projected onto
each colour frame; CAMshift moves and scales the T-shirt's box between frames; the
back-projection inside the box masks the depth image, which is deprojected into a cloud;
statistical outlier removal, a 1 cm voxel grid and zero mean follow; ESF and VFH describe the
result. OpenCV does the image side (``cv2.calcBackProject``, ``cv2.CamShift``), the
point-cloud side is ``services.perception.descriptors``. Segmentation is never used here: it
is the tests' ground truth, so the same code runs on a real Kinect.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from services.perception import descriptors

HUE_RANGE = 180
"""OpenCV's 8-bit hue spans 0..179 (degrees / 2)"""


@dataclass(frozen=True)
class PipelineParams:
    """Parameters of the depth pipeline; the perception service's config carries them."""

    hue_prior_deg: tuple[float, float] = (200.0, 250.0)
    """hue range (degrees, 0-360) that finds the T-shirt when no box is given: the simulated shirt is blue"""
    sat_min: int = 60
    """pixels less saturated than this (0-255) carry no reliable hue: left out of histogram and mask"""
    val_min: int = 40
    """pixels darker than this (0-255) likewise"""
    hist_bins: int = 30
    """hue histogram bins over OpenCV's 0-180 hue (6 degrees each)"""
    calibration_frames: int = 5
    """the colour model learned at start is refined over this many frames"""
    min_colour_pixels: int = 150
    """fewest coloured pixels a calibration needs (fewer: the T-shirt is not in view)"""
    backproject_min: int = 40
    """back-projection value (0-255) from which a pixel counts as T-shirt"""
    box_margin: float = 0.15
    """the depth is masked inside the track box grown by this fraction of its size on each side (CAMshift's
    window follows the back-projection's moments and cuts off the shirt's sleeves and hem)"""
    min_track_pixels: int = 100
    """a track box holding fewer T-shirt pixels than this is lost and re-seeded"""
    depth_range_m: tuple[float, float] = (0.5, 4.5)
    """valid depth, metres (Kinect v2); outside, 0, NaN and inf are dropped"""
    sor_k: int = 30
    """statistical outlier removal: neighbours per point"""
    sor_std_mul: float = 1.0
    """statistical outlier removal: keep where the mean neighbour distance is below mean + std_mul * std"""
    leaf_m: float = 0.01
    """voxel grid leaf, metres (the seed's 1 cm)"""
    normal_radius_m: float = 0.03
    """VFH's normal estimation radius, metres"""
    esf_seed: int = 0
    """seed of ESF's random samples (each frame draws the same sequence, so a still shirt gives one histogram)"""
    min_points: int = 20
    """fewest cloud points (after the voxel grid) the descriptors are computed from"""

    def validate(self) -> None:
        lo, hi = self.hue_prior_deg
        if not (0.0 <= lo < hi <= 360.0):
            raise ValueError(f"hue_prior_deg: need 0 <= low < high <= 360, got {self.hue_prior_deg}")
        for name in ("sat_min", "val_min", "backproject_min"):
            if not 0 <= getattr(self, name) <= 255:
                raise ValueError(f"{name}: must be in 0..255, got {getattr(self, name)}")
        if not 2 <= self.hist_bins <= HUE_RANGE:
            raise ValueError(f"hist_bins: must be in 2..{HUE_RANGE}, got {self.hist_bins}")
        dlo, dhi = self.depth_range_m
        if not (0.0 < dlo < dhi):
            raise ValueError(f"depth_range_m: need 0 < near < far, got {self.depth_range_m}")
        for name in ("calibration_frames", "min_colour_pixels", "min_track_pixels", "sor_k", "min_points"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.box_margin <= 1.0:
            raise ValueError(f"box_margin: must be in [0, 1], got {self.box_margin}")
        for name in ("leaf_m", "normal_radius_m", "sor_std_mul"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name}: must be positive, got {getattr(self, name)}")


SEARCH_MARGIN = 0.5
"""while tracking, the back-projection covers the last box grown by this fraction of its size on each side"""

Box = tuple[int, int, int, int]
"""(x, y, width, height), image pixels"""


class FrameError(ValueError):
    """A frame the pipeline cannot use (wrong size, encoding, calibration); the service counts and skips it."""


class CalibrationError(ValueError):
    """The colour model could not be learned (the T-shirt is not in view or the box is bad)."""


@dataclass
class Frame:
    """One RGB-D frame: colour, depth and the intrinsics they were taken with."""

    rgb: np.ndarray
    """(H, W, 3) uint8"""
    depth: np.ndarray
    """(H, W) float32 metres along the optical axis, 0 = invalid"""
    K: np.ndarray
    """(3, 3) pinhole intrinsics, pixels"""
    stamp_ns: int = 0

    def check(self) -> None:
        if self.rgb.ndim != 3 or self.rgb.shape[2] != 3 or self.rgb.dtype != np.uint8:
            raise FrameError(f"rgb must be (H, W, 3) uint8, got {self.rgb.shape} {self.rgb.dtype}")
        if self.depth.ndim != 2 or self.depth.shape != self.rgb.shape[:2]:
            raise FrameError(f"depth {self.depth.shape} does not match rgb {self.rgb.shape[:2]}")
        k = np.asarray(self.K, dtype=np.float64)
        if k.shape != (3, 3) or not np.isfinite(k).all() or k[0, 0] <= 0 or k[1, 1] <= 0:
            raise FrameError(f"intrinsics must be a finite (3, 3) matrix with fx, fy > 0, got {k.tolist()}")


@dataclass
class Result:
    """What the pipeline made of one frame; ``esf``/``vfh`` are None with ``empty_reason`` when nothing was seen."""

    stamp_ns: int
    mask: np.ndarray
    """(H, W) uint8, 255 where the T-shirt was seen (inside the box, valid depth)"""
    box: Box
    tracking: bool
    cloud: np.ndarray
    """(V, 3) float32 metres in the camera's optical frame: the voxel grid's centroids (mean not removed)"""
    centroid: np.ndarray
    raw_points: int
    inlier_points: int
    esf: np.ndarray | None
    vfh: np.ndarray | None
    empty_reason: str
    timings_ms: dict[str, float] = field(default_factory=dict)


class ColourModel:
    """The T-shirt's hue histogram (OpenCV's, 0..255 after normalising) and where it was learned."""

    def __init__(self, params: PipelineParams):
        self.p = params
        self.hist: np.ndarray | None = None
        self._acc = np.zeros((params.hist_bins, 1), np.float32)
        self.frames = 0
        self.box: Box | None = None
        self.pixels = 0

    def _coloured(self, hsv: np.ndarray) -> np.ndarray:
        return cv2.inRange(hsv, (0, self.p.sat_min, self.p.val_min), (HUE_RANGE, 255, 255))

    def find(self, hsv: np.ndarray) -> tuple[Box, np.ndarray]:
        """The largest blob of coloured pixels within the hue prior: its box and mask (CalibrationError if none)."""
        lo, hi = (int(round(d / 2.0)) for d in self.p.hue_prior_deg)
        mask = cv2.inRange(hsv, (lo, self.p.sat_min, self.p.val_min), (min(hi, HUE_RANGE - 1), 255, 255))
        count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        if count <= 1:
            raise CalibrationError(f"no pixel of hue {self.p.hue_prior_deg} deg in view")
        best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        area = int(stats[best, cv2.CC_STAT_AREA])
        if area < self.p.min_colour_pixels:
            raise CalibrationError(f"largest blob of hue {self.p.hue_prior_deg} deg has {area} pixels "
                                   f"(need {self.p.min_colour_pixels}): is the T-shirt in view?")
        x, y, w, h = (int(v) for v in stats[best, :4])
        return (x, y, w, h), np.where(labels == best, 255, 0).astype(np.uint8)

    def learn(self, hsv: np.ndarray, box: Box | None, *, reset: bool) -> Box:
        """Add the coloured pixels in ``box`` (found by the hue prior when None) to the histogram; returns the box."""
        if box is None:
            box, mask = self.find(hsv)
        else:
            box = clip_box(box, hsv.shape)
            if box[2] <= 0 or box[3] <= 0:
                raise CalibrationError(f"box {box} lies outside the {hsv.shape[1]}x{hsv.shape[0]} image")
            mask = np.zeros(hsv.shape[:2], np.uint8)
            x, y, w, h = box
            mask[y:y + h, x:x + w] = self._coloured(hsv[y:y + h, x:x + w])
            n = int(np.count_nonzero(mask))
            if n < self.p.min_colour_pixels:
                raise CalibrationError(f"box {box} holds {n} coloured pixels (need {self.p.min_colour_pixels}): "
                                       "is the T-shirt in it?")
        hist = cv2.calcHist([hsv], [0], mask, [self.p.hist_bins], [0, HUE_RANGE]).reshape(-1, 1)
        if reset:
            self._acc[:] = 0
            self.frames = 0
        self._acc += hist
        self.frames += 1
        self.hist = cv2.normalize(self._acc, None, 0, 255, cv2.NORM_MINMAX)
        self.box = box
        self.pixels = int(hist.sum())
        return box

    def backproject(self, hsv: np.ndarray) -> np.ndarray:
        bp = cv2.calcBackProject([hsv], [0], self.hist, [0, HUE_RANGE], 1)
        # unsaturated or dark pixels have no trustworthy hue (the seed's OpenCV recipe masks them)
        return cv2.bitwise_and(bp, self._coloured(hsv))


def clip_box(box: Box, shape: tuple[int, ...]) -> Box:
    h_img, w_img = shape[:2]
    x, y, w, h = (int(v) for v in box)
    x0, y0 = max(0, x), max(0, y)
    x1, y1 = min(w_img, x + w), min(h_img, y + h)
    return (x0, y0, max(0, x1 - x0), max(0, y1 - y0))


def grow_box(box: Box, margin: float, shape: tuple[int, ...]) -> Box:
    """``box`` grown by ``margin`` of its width and height on each side, clipped to the image."""
    x, y, w, h = box
    dx, dy = int(round(w * margin)), int(round(h * margin))
    return clip_box((x - dx, y - dy, w + 2 * dx, h + 2 * dy), shape)


class Deprojector:
    """Depth image -> points in the optical frame, with per-pixel rays cached per (intrinsics, size)."""

    def __init__(self) -> None:
        self._key: tuple | None = None
        self._ray_x = self._ray_y = None

    def rays(self, K: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        key = (tuple(np.asarray(K, np.float64).ravel()), shape)
        if key != self._key:
            fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
            h, w = shape
            self._ray_x = ((np.arange(w, dtype=np.float64) - cx) / fx).astype(np.float32)
            self._ray_y = ((np.arange(h, dtype=np.float64) - cy) / fy).astype(np.float32)
            self._key = key
        return self._ray_x, self._ray_y

    def __call__(self, depth: np.ndarray, mask: np.ndarray, K: np.ndarray, *, origin: tuple[int, int] = (0, 0),
                 image_shape: tuple[int, int] | None = None) -> np.ndarray:
        """(N, 3) float32 points (x right, y down, z forward, metres) of the masked pixels.

        ``depth`` and ``mask`` may be a crop, whose top-left pixel is ``origin`` (x, y), of an image of ``image_shape``."""
        rx, ry = self.rays(K, image_shape or depth.shape)
        v, u = np.nonzero(mask)
        z = depth[v, u].astype(np.float32, copy=False)
        out = np.empty((len(z), 3), np.float32)
        np.multiply(rx[u + origin[0]], z, out=out[:, 0])
        np.multiply(ry[v + origin[1]], z, out=out[:, 1])
        out[:, 2] = z
        return out


class Pipeline:
    """The state of one camera's pipeline (colour model, track box) and its per-frame step."""

    def __init__(self, params: PipelineParams | None = None):
        self.p = params or PipelineParams()
        self.p.validate()
        self.model = ColourModel(self.p)
        self.box: Box | None = None
        self.deproject = Deprojector()
        self.lost = 0
        """frames whose track was lost (re-seeded or not found)"""

    def calibrate(self, frame: Frame, box: Box | None = None) -> Box:
        """Relearn the colour model from ``box`` (or the hue prior) in ``frame``; the track restarts there."""
        frame.check()
        hsv = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2HSV)
        self.box = self.model.learn(hsv, box, reset=True)
        return self.box

    def _backproject(self, rgb: np.ndarray, roi: Box | None) -> np.ndarray:
        """The colour model's back-projection (0..255) over ``roi`` (the whole image when None), 0 elsewhere."""
        if roi is None:
            return self.model.backproject(cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV))
        x, y, w, h = roi
        bp = np.zeros(rgb.shape[:2], np.uint8)
        if w > 0 and h > 0:
            bp[y:y + h, x:x + w] = self.model.backproject(cv2.cvtColor(rgb[y:y + h, x:x + w], cv2.COLOR_RGB2HSV))
        return bp

    def _seed(self, bp: np.ndarray) -> Box | None:
        """A new track box: the largest blob of the back-projection (None when too small)."""
        _, strong = cv2.threshold(bp, self.p.backproject_min - 1, 255, cv2.THRESH_BINARY)
        count, _, stats, _ = cv2.connectedComponentsWithStats(strong, connectivity=8)
        if count <= 1:
            return None
        best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        if stats[best, cv2.CC_STAT_AREA] < self.p.min_track_pixels:
            return None
        return tuple(int(v) for v in stats[best, :4])  # type: ignore[return-value]

    def process(self, frame: Frame) -> Result:
        """One frame through every stage; FrameError for an unusable frame (nothing changes then)."""
        frame.check()
        t0 = time.perf_counter()
        times: dict[str, float] = {}

        def lap(name: str, since: float) -> float:
            now = time.perf_counter()
            times[name] = (now - since) * 1e3
            return now

        h, w = frame.depth.shape
        empty = np.zeros((h, w), np.uint8)
        t = t0
        if self.model.hist is None or self.model.frames < self.p.calibration_frames:
            try:  # learned at start from the first frames that show the T-shirt
                box = self.model.learn(cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2HSV), None, reset=False)
                if self.box is None:
                    self.box = box
            except CalibrationError:
                pass
            t = lap("colour_model", t)
        if self.model.hist is None:
            return self._empty(frame, empty, (0, 0, 0, 0), False, "no colour model yet: the T-shirt was not found", times, t0)
        # While tracking, only the neighbourhood of the last box is converted and back-projected (the
        # shirt moves far less than its size between frames at 15-30 Hz); the whole image when lost.
        bp = self._backproject(frame.rgb, grow_box(self.box, SEARCH_MARGIN, (h, w)) if self.box else None)
        t = lap("backproject", t)

        tracking = True
        if self.box is None or self.box[2] <= 0 or self.box[3] <= 0:
            bp = self._backproject(frame.rgb, None)
            self.box = self._seed(bp)
            tracking = False
        if self.box is not None:
            crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 10, 1.0)
            _, window = cv2.CamShift(bp, self.box, crit)
            window = clip_box(window, bp.shape)
            x, y, bw, bh = window
            inside = int(np.count_nonzero(bp[y:y + bh, x:x + bw] >= self.p.backproject_min)) if bw and bh else 0
            if inside < self.p.min_track_pixels:
                bp = self._backproject(frame.rgb, None)
                seed = self._seed(bp)  # lost: re-seed from the whole image
                tracking = False
                if seed is not None:
                    _, window = cv2.CamShift(bp, seed, crit)
                    window = clip_box(window, bp.shape)
                else:
                    window = None
            self.box = window
        if not tracking:
            self.lost += 1
        t = lap("camshift", t)
        if self.box is None:
            return self._empty(frame, empty, (0, 0, 0, 0), False, "T-shirt not found in the back-projection", times, t0)

        x, y, bw, bh = grow_box(self.box, self.p.box_margin, bp.shape)
        lo, hi = self.p.depth_range_m
        roi_bp = bp[y:y + bh, x:x + bw]
        roi_d = frame.depth[y:y + bh, x:x + bw]
        with np.errstate(invalid="ignore"):
            valid = (roi_bp >= self.p.backproject_min) & (roi_d >= lo) & (roi_d <= hi)  # NaN and inf fail both
        mask = empty.copy()
        mask[y:y + bh, x:x + bw][valid] = 255
        raw = self.deproject(roi_d, valid, frame.K, origin=(x, y), image_shape=(h, w))  # only the box is searched
        t = lap("mask_deproject", t)
        if len(raw) <= self.p.sor_k:
            return self._empty(frame, mask, self.box, tracking, f"{len(raw)} masked points with valid depth", times, t0,
                               raw_points=len(raw))
        inliers = descriptors.statistical_outlier_removal(raw, k=self.p.sor_k, std_mul=self.p.sor_std_mul)
        t = lap("outlier_removal", t)
        cloud = descriptors.voxel_grid(inliers, leaf=self.p.leaf_m)
        t = lap("voxel_grid", t)
        centroid = cloud.astype(np.float64).mean(axis=0)
        centred = (cloud - centroid).astype(np.float32)
        t = lap("zero_mean", t)
        if len(cloud) < self.p.min_points:
            return self._empty(frame, mask, self.box, tracking, f"{len(cloud)} cloud points (need {self.p.min_points})",
                               times, t0, raw_points=len(raw), inlier_points=len(inliers), cloud=cloud, centroid=centroid)
        esf = vfh = None
        reason = ""
        try:
            # the camera, seen from the zero-mean cloud: VFH's normals and viewpoint part face it
            vfh = descriptors.vfh(centred, radius=self.p.normal_radius_m, viewpoint=tuple(-centroid))
            t = lap("normals_vfh", t)
            esf = descriptors.esf(centred, seed=self.p.esf_seed)
            t = lap("esf", t)
        except ValueError as exc:  # a degenerate cloud (collinear, no normals): an explicitly empty result
            esf = vfh = None
            reason = str(exc)
        times["total"] = (time.perf_counter() - t0) * 1e3
        return Result(frame.stamp_ns, mask, self.box, tracking, cloud, centroid, len(raw), len(inliers), esf, vfh,
                      reason, times)

    def _empty(self, frame: Frame, mask: np.ndarray, box: Box, tracking: bool, reason: str, times: dict, t0: float, *,
               raw_points: int = 0, inlier_points: int = 0, cloud: np.ndarray | None = None,
               centroid: np.ndarray | None = None) -> Result:
        times["total"] = (time.perf_counter() - t0) * 1e3
        return Result(frame.stamp_ns, mask, box, tracking, np.zeros((0, 3), np.float32) if cloud is None else cloud,
                      np.zeros(3) if centroid is None else centroid, raw_points, inlier_points, None, None, reason, times)
