"""The stateful frame tree: static and stamped parent -> child transforms in, T_target_source lookups and edges out."""

from __future__ import annotations

import bisect
import threading
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .conventions import TransformError
from .quaternions import matrix_to_quat, quat_slerp, quat_to_matrix
from .se3 import invert_transform, validate_transform


class FrameTreeError(TransformError):
    """Unknown frame, disconnected frames, bad edge, or a time outside the buffer."""


@dataclass(frozen=True)
class FrameEdge:
    """One parent -> child edge: ``p_parent = R(quaternion_wxyz) p_child + translation``.

    ``quaternion_wxyz`` is Hamilton (w, x, y, z), canonical. Foxglove's FrameTransform
    names its fields x, y, z, w: map them by name. ``stamp_ns`` is None for static edges.
    """

    parent: str
    child: str
    stamp_ns: int | None
    translation: NDArray[np.float64]
    quaternion_wxyz: NDArray[np.float64]
    static: bool


class _Buffer:
    """Time-sorted samples of one dynamic edge."""

    __slots__ = ("stamps", "quats", "trans")

    def __init__(self) -> None:
        self.stamps: list[int] = []
        self.quats: list[NDArray[np.float64]] = []
        self.trans: list[NDArray[np.float64]] = []


def _check_name(name: object, what: str) -> str:
    if not isinstance(name, str) or not name:
        raise FrameTreeError(f"{what} frame name must be a non-empty string; got {name!r}")
    return name


def _check_stamp(stamp_ns: object) -> int:
    if isinstance(stamp_ns, (bool, np.bool_)) or not isinstance(stamp_ns, (int, np.integer)):
        raise FrameTreeError(f"stamp_ns must be an integer number of nanoseconds; got {stamp_ns!r}")
    return int(stamp_ns)


def _single_transform(T: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    a = validate_transform(T)
    if a.shape != (4, 4):
        raise FrameTreeError(f"an edge transform must be a single 4 x 4 matrix; got shape {a.shape}")
    return matrix_to_quat(a[:3, :3], convention="hamilton"), a[:3, 3].copy()


def _qt_to_T(q: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.eye(4)
    out[:3, :3] = quat_to_matrix(q, convention="hamilton")
    out[:3, 3] = t
    return out


class FrameTree:
    """Named frames joined by static and time-stamped transforms, like ROS tf2.

    Each frame has at most one parent; an edge (parent, child, T) means
    ``p_parent = T p_child``. ``lookup(target, source, stamp_ns)`` returns
    T_target_source through the frames' common ancestor. Dynamic edges keep
    ``buffer_ns`` of history behind their newest sample; between samples the rotation is
    slerped and the translation lerped. Thread-safe.
    """

    def __init__(self, *, buffer_ns: int = 10_000_000_000) -> None:
        b = _check_stamp(buffer_ns)
        if b <= 0:
            raise FrameTreeError(f"buffer_ns must be positive; got {b}")
        self.buffer_ns = b
        self._parent: dict[str, str] = {}
        self._static: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        self._dynamic: dict[str, _Buffer] = {}
        self._frames: dict[str, None] = {}  # insertion-ordered set
        self._lock = threading.RLock()

    # -- building
    def _attach(self, parent: str, child: str, *, static: bool) -> None:
        parent = _check_name(parent, "parent")
        child = _check_name(child, "child")
        if parent == child:
            raise FrameTreeError(f"frame {child!r} cannot be its own parent")
        old = self._parent.get(child)
        if old is not None and old != parent:
            raise FrameTreeError(f"frame {child!r} already has parent {old!r}; a frame has one parent (got {parent!r})")
        if old is None:
            f: str | None = parent  # refuse cycles: child must not be an ancestor of parent
            while f is not None:
                if f == child:
                    raise FrameTreeError(f"edge {parent!r} -> {child!r} would make a cycle")
                f = self._parent.get(f)
        if static and child in self._dynamic:
            raise FrameTreeError(f"edge {parent!r} -> {child!r} is time-stamped; cannot make it static")
        if not static and child in self._static:
            raise FrameTreeError(f"edge {parent!r} -> {child!r} is static; cannot add time-stamped samples")
        self._parent[child] = parent
        self._frames.setdefault(parent)
        self._frames.setdefault(child)

    def set_static(self, parent: str, child: str, T: ArrayLike) -> None:
        """Set (or replace) the time-invariant transform T_parent_child."""
        q, t = _single_transform(T)
        with self._lock:
            self._attach(parent, child, static=True)
            self._static[child] = (q, t)

    def set(self, parent: str, child: str, T: ArrayLike, stamp_ns: int) -> None:
        """Add the sample T_parent_child at ``stamp_ns``; a repeated stamp replaces it.

        Samples older than ``buffer_ns`` behind the edge's newest are dropped; adding one
        that is already that old raises FrameTreeError.
        """
        stamp = _check_stamp(stamp_ns)
        q, t = _single_transform(T)
        with self._lock:
            buf = self._dynamic.get(child)
            if buf is not None and buf.stamps and stamp < buf.stamps[-1] - self.buffer_ns:
                raise FrameTreeError(
                    f"stamp {stamp} ns for {parent!r} -> {child!r} is older than the buffer "
                    f"(newest {buf.stamps[-1]} ns, buffer {self.buffer_ns} ns)"
                )
            self._attach(parent, child, static=False)
            if buf is None:
                buf = self._dynamic[child] = _Buffer()
            i = bisect.bisect_left(buf.stamps, stamp)
            if i < len(buf.stamps) and buf.stamps[i] == stamp:
                buf.quats[i], buf.trans[i] = q, t
            else:
                buf.stamps.insert(i, stamp)
                buf.quats.insert(i, q)
                buf.trans.insert(i, t)
            cut = bisect.bisect_left(buf.stamps, buf.stamps[-1] - self.buffer_ns)
            if cut:
                del buf.stamps[:cut], buf.quats[:cut], buf.trans[:cut]

    # -- queries
    def frames(self) -> list[str]:
        """All known frame names, in the order they were first seen."""
        with self._lock:
            return list(self._frames)

    def parent(self, frame: str) -> str | None:
        """Parent of ``frame`` (None for a root)."""
        with self._lock:
            self._require(frame)
            return self._parent.get(frame)

    def _require(self, frame: str) -> None:
        if frame not in self._frames:
            known = ", ".join(repr(f) for f in self._frames) or "none"
            raise FrameTreeError(f"unknown frame {frame!r} (known frames: {known})")

    def _chain(self, frame: str) -> list[str]:
        out = [frame]
        while out[-1] in self._parent:
            out.append(self._parent[out[-1]])
        return out

    def _path(self, target: str, source: str) -> tuple[list[str], list[str]]:
        """Frames below the common ancestor on each side (each listed with its own edge)."""
        self._require(target)
        self._require(source)
        up_t = self._chain(target)
        up_s = self._chain(source)
        if up_t[-1] != up_s[-1]:
            raise FrameTreeError(
                f"frames {target!r} and {source!r} are not connected (roots {up_t[-1]!r} and {up_s[-1]!r})"
            )
        on_t = set(up_t)
        k = next(i for i, f in enumerate(up_s) if f in on_t)
        anc = up_s[k]
        return up_t[: up_t.index(anc)], up_s[:k]

    def _edge_at(self, child: str, stamp: int | None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if child in self._static:
            return self._static[child]
        buf = self._dynamic[child]
        if stamp is None:
            return buf.quats[-1], buf.trans[-1]
        st = buf.stamps
        if not st[0] <= stamp <= st[-1]:
            raise FrameTreeError(
                f"time {stamp} ns is outside the buffer of edge {self._parent[child]!r} -> {child!r} "
                f"[{st[0]}, {st[-1]}] ns"
            )
        i = bisect.bisect_left(st, stamp)
        if st[i] == stamp:
            return buf.quats[i], buf.trans[i]
        t0, t1 = st[i - 1], st[i]
        f = (stamp - t0) / (t1 - t0)  # exact integer differences, one rounding
        q = quat_slerp(buf.quats[i - 1], buf.quats[i], f, convention="hamilton")
        tr = (1.0 - f) * buf.trans[i - 1] + f * buf.trans[i]
        return q, tr

    def _common_stamp(self, edges: list[str]) -> int | None:
        dyn = [self._dynamic[c] for c in edges if c in self._dynamic]
        if not dyn:
            return None
        newest = min(b.stamps[-1] for b in dyn)
        oldest = max(b.stamps[0] for b in dyn)
        if newest < oldest:
            raise FrameTreeError(
                f"the time-stamped edges on this path share no time (latest common {newest} ns < {oldest} ns)"
            )
        return newest

    def latest_common_stamp_ns(self, target: str, source: str) -> int | None:
        """Newest time at which every time-stamped edge between the frames has data
        (None when the path is all static). This is what ``lookup(..., None)`` uses."""
        with self._lock:
            a, b = self._path(target, source)
            return self._common_stamp(a + b)

    def lookup(self, target: str, source: str, stamp_ns: int | None = None) -> NDArray[np.float64]:
        """T_target_source (4 x 4): maps points in ``source`` into ``target``.

        ``stamp_ns=None`` uses the latest common time of the path's time-stamped edges
        (like tf2's time 0). Raises FrameTreeError for an unknown frame, disconnected
        frames, or a time outside an edge's buffer (no extrapolation).
        """
        stamp = None if stamp_ns is None else _check_stamp(stamp_ns)
        with self._lock:
            up_t, up_s = self._path(target, source)
            if stamp is None:
                stamp = self._common_stamp(up_t + up_s)

            def to_ancestor(chain: list[str]) -> NDArray[np.float64]:
                m = np.eye(4)
                for f in chain:  # T_anc_f = T_anc_parent(f) @ T_parent(f)_f, leaf first
                    m = _qt_to_T(*self._edge_at(f, stamp)) @ m
                return m

            t_anc_src = to_ancestor(up_s)
            t_anc_tgt = to_ancestor(up_t)
        return invert_transform(t_anc_tgt) @ t_anc_src

    def can_transform(self, target: str, source: str, stamp_ns: int | None = None) -> bool:
        """Whether :meth:`lookup` would succeed."""
        try:
            self.lookup(target, source, stamp_ns)
        except FrameTreeError:
            return False
        return True

    def edges(self, stamp_ns: int | None = None) -> list[FrameEdge]:
        """Every edge, for publishing (e.g. a Foxglove FrameTransforms message).

        Dynamic edges give their newest sample (``stamp_ns=None``) or their value
        interpolated at ``stamp_ns`` (FrameTreeError if outside their buffer).
        """
        stamp = None if stamp_ns is None else _check_stamp(stamp_ns)
        out: list[FrameEdge] = []
        with self._lock:
            for child, parent in self._parent.items():
                q, t = self._edge_at(child, stamp)
                if child in self._static:
                    st: int | None = None
                else:
                    st = self._dynamic[child].stamps[-1] if stamp is None else stamp
                out.append(FrameEdge(parent, child, st, t.copy(), q.copy(), child in self._static))
        return out
