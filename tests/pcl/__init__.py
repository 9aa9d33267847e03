"""A reference harness around PCL 1.13 (Debian's shared libraries): runs PCL's filters and descriptors on
our clouds so tests and benchmarks can compare our Python implementations with PCL, and time PCL.

    ref = PclReference.build()                      # PclUnavailable(reason) when it cannot be built
    r = ref.stage("vfh", points, radius=0.03, viewpoint=(0, 0, 0), repeat=5)
    r.output, r.ms, r.part_ms                       # (308,) histogram, median ms, median ms per part
    p = ref.pipeline(points, k=50, std_mul=1.0, leaf=0.01, radius=0.03, viewpoint=(0, 0, 0), seed=1, repeat=5)
    p.outputs["esf"], p.ms["normals"]

Build. `tests/pcl/pcl_ref.cpp` is compiled once (g++ -std=c++17 -O2, about 30 s) into
`$XDG_CACHE_HOME/valet/pcl-ref/<hash>/pcl_ref` (default `~/.cache/valet/pcl-ref/`), the hash covering the
source, the flags, the compiler and the PCL version; a later build() reuses it. Needs, from apt
(`scripts/setup.sh test` as root installs them): the runtime libraries libpcl-{features,filters,search,
kdtree,common}1.13, g++, libeigen3-dev and libboost-dev (both header-only). The PCL headers come from the
`libpcl-dev` .deb and the FLANN headers (`pcl/kdtree/kdtree_flann.h` includes `flann/util/params.h`)
from `libflann-dev`: both are fetched with `apt-get download` and unpacked with `dpkg-deb -x` into
`<cache>/debs/`, never installed (libpcl-dev depends on ~420 packages, libflann-dev on HDF5 and MPI);
that needs no root. We link the `.so.1.13` files by full path (the unversioned symlinks belong to the
-dev packages). Two processes building at once each build in a private temp dir and rename it into
place; the first rename wins.

Stages (what PCL 1.13 does; all in float32 like PCL, one thread, timed with steady_clock inside C++
around the PCL calls only, `repeat` runs, `ms` is the median):

- "sor": StatisticalOutlierRemoval(k=mean_k, std_mul). PCL asks its KdTree for k+1 neighbours and skips
  the first (the query itself), so k counts the other points; mean distance d_i = sum of sqrt of the k
  squared float distances / k, stored as float. mean and sample std (n - 1) over the valid points, in
  double; a point is kept when d_i <= mean + std_mul * std (strictly greater is removed). Output keeps
  the input order.
- "voxel": VoxelGrid(leaf): voxel ijk = floor(p * (1 / leaf)) in float (1/leaf rounded to float first),
  minus the min over the cloud; the voxels are ordered by i + j * dx + k * dx * dy (dx, dy = voxel counts
  of the bounding box); centroid = float32 sum of the voxel's points / count. The point order inside a
  voxel (hence the float sum's rounding) comes from an unstable integer sort: compare as sets.
- "normals": NormalEstimation with radiusSearch(radius) on a sorted KdTree: neighbours with squared
  float distance strictly < radius^2 (FLANN), the query included and first; fewer than 3 -> NaN normal
  and curvature. Covariance in float, shifted by the first neighbour (the query point). PCL's own
  eigen33: the matrix scaled by its largest |entry|, closed-form cubic roots (if |det| of the scaled
  matrix < FLT_EPSILON the smallest root is taken as 0; that happens on near noise-free flat patches,
  below ~1e-5 m of noise at r = 3 cm, whose curvature is then exactly 0), eigenvector = the longest cross
  product of two rows of (M - lambda I), normalised; flipped when (viewpoint - p) . n < 0.
  curvature = |lambda0 / trace| (0 when trace == 0). Output (N,3) normals; `extra["curvature"]` (N,).
- "vfh": VFHEstimation, defaults: no search radius is used (VFH is one signature of the whole cloud).
  c = float mean of the points, w = 1 (compute3DCentroid); nc = mean of the normals, NOT renormalised.
  For each point p_i, n_i: PCL's computePairFeatures(c, nc, p_i, n_i) (d = p_i - c; swap the pair when
  acos|nc.d/|d|| > acos|n_i.d/|d||; Darboux frame u = n1, v = d x u / |d x u|, w = u x v;
  f1 = atan2(w.n2, u.n2), f2 = v.n2, f3 = +-u.d/|d|; skipped when |d| or |d x u| is 0). Bins (45 each):
  floor(45 * (f + pi) / (2 pi)) clamped, for f2 and f3 too, so those only fill the middle bins; each
  counts 100 / (N - 1). The distance part (45 bins) stays 0 (size component off). Viewpoint part
  (128 bins): dv = (viewpoint, 0) - (c, 1) normalised as a 4-vector (the w = -1 is in the norm), bin
  floor(128 * (n_i . dv + 1) / 2) clamped, each counts 100 / N. Layout f1 f2 f3 f4 vp = 308. A zero-mean
  cloud seen from viewpoint (0, 0, 0) (the pipeline's default) has dv ~ (0, 0, 0, -1): its whole viewpoint
  part lands in bins 63/64, split by rounding noise. With `normals` given they are used as given;
  otherwise they are estimated as in "normals" and that time counts in the stage time ("normals + VFH",
  parts "normals", "nan_filter", "vfh"). Points whose normal is not finite are removed before VFH in both
  cases: PCL's VFH bins every normal it gets, so one NaN normal puts a NaN through
  `static_cast<size_t>(floor(NaN))` (undefined behaviour) in its viewpoint histogram. `info["kept"]` is
  the number of points VFH saw. PCL's VFH wants a search tree it does not use: it is built inside the
  timed call (the normals' tree is reused when no point was dropped).
- "esf": ESFEstimation, defaults, output (640,) as PCL returns it (it normalises to sum 1 itself).
  PCL calls `srand(time(nullptr))` at the start of every compute and draws indices with glibc's
  `rand() % N`; pcl_ref interposes its own `time()`, so with `seed=S` PCL's call becomes `srand(S)`
  (same seed, same histogram; different seeds, independent draws). Without a seed it is the wall clock in
  seconds, as in PCL. PCL's sampling loop never ends when no triple can be accepted (fewer than 3 points,
  fewer than 3 distinct points, points exactly collinear): the program runs under `timeout` seconds and
  a PclTimeout says so instead of hanging.

Protocol with the program: see the top of pcl_ref.cpp (float32 files in a temp dir, one line of JSON on
stdout).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["PclError", "PclReference", "PclTimeout", "PclUnavailable", "PipelineResult", "StageResult"]

SOURCE = Path(__file__).with_name("pcl_ref.cpp")
CXXFLAGS = ["-std=c++17", "-O2", "-DNDEBUG"]
LIBS = ["features", "filters", "search", "kdtree", "common"]
PCL_SO_VERSION = "1.13"
HINT = "run scripts/setup.sh test as root"
STAGES = ("sor", "voxel", "normals", "vfh", "esf")


class PclUnavailable(RuntimeError):
    """The reference program cannot be built here; str() is one line saying what is missing and how."""


class PclError(RuntimeError):
    """pcl_ref ran but failed."""


class PclTimeout(PclError):
    """pcl_ref did not finish within its timeout (PCL's ESF loops forever on degenerate clouds)."""


@dataclass
class StageResult:
    name: str
    output: np.ndarray  # sor/voxel (M,3), normals (N,3), vfh (308,), esf (640,)
    ms: float  # median over the repetitions of the stage time (vfh: normals + filter + VFH when estimated)
    times: dict[str, list[float]]  # every timed part, one entry per repetition
    extra: dict[str, np.ndarray] = field(default_factory=dict)  # normals: {"curvature": (N,)}
    info: dict[str, float] = field(default_factory=dict)

    @property
    def part_ms(self) -> dict[str, float]:
        return {k: statistics.median(v) for k, v in self.times.items()}


@dataclass
class PipelineResult:
    outputs: dict[str, np.ndarray]  # sor, voxel, demean, normals, curvature, vfh, esf
    ms: dict[str, float]  # median ms: sor voxel demean normals nan_filter vfh normals_vfh esf total
    times: dict[str, list[float]]
    info: dict[str, float] = field(default_factory=dict)  # kept (points VFH saw), centroid_x/y/z


def _cache_root() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "valet" / "pcl-ref"


def _lib_dirs() -> list[Path]:
    dirs = []
    try:
        arch = subprocess.run(["gcc", "-print-multiarch"], capture_output=True, text=True, timeout=30).stdout.strip()
        if arch:
            dirs.append(Path("/usr/lib") / arch)
    except (OSError, subprocess.SubprocessError):
        pass
    return dirs + [Path("/usr/lib"), Path("/usr/lib64")]


def _find_libs() -> list[Path]:
    found, missing = [], []
    dirs = _lib_dirs()
    for lib in LIBS:
        name = f"libpcl_{lib}.so.{PCL_SO_VERSION}"
        hit = next((d / name for d in dirs if (d / name).exists()), None)
        (found if hit else missing).append(hit or f"libpcl-{lib}{PCL_SO_VERSION}")
    if missing:
        raise PclUnavailable(f"PCL {PCL_SO_VERSION} runtime libraries missing ({' '.join(map(str, missing))}): {HINT}")
    return found


def _dpkg_version(package: str) -> str:
    try:
        out = subprocess.run(
            ["dpkg-query", "-W", "-f=${Version}", package], capture_output=True, text=True, timeout=30
        )
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip() if out.returncode == 0 else ""


def _unpacked_deb(package: str, version: str, probe: str) -> Path:
    """`apt-get download package[=version]` and `dpkg-deb -x` it into the cache (once); returns the root."""
    tag = f"{package}_{version or 'candidate'}".replace(":", "%")
    root = _cache_root() / "debs" / tag
    if (root / probe).exists():
        return root
    if not shutil.which("apt-get") or not shutil.which("dpkg-deb"):
        raise PclUnavailable(f"need apt-get and dpkg-deb to fetch the {package} headers (a Debian system)")
    root.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=root.parent, prefix=f".{tag}.") as tmp:
        spec = f"{package}={version}" if version else package
        dl = subprocess.run(["apt-get", "download", spec], cwd=tmp, capture_output=True, text=True, timeout=600)
        debs = list(Path(tmp).glob("*.deb"))
        if dl.returncode != 0 or len(debs) != 1:
            why = (dl.stderr.strip().splitlines() or ["no .deb"])[-1]
            raise PclUnavailable(f"apt-get download {spec} failed ({why}); the headers come from that .deb")
        tree = Path(tmp) / "tree"
        subprocess.run(["dpkg-deb", "-x", str(debs[0]), str(tree)], check=True, capture_output=True, timeout=600)
        if not (tree / probe).exists():
            raise PclUnavailable(f"{debs[0].name} has no {probe}")
        try:
            tree.rename(root)
        except OSError:  # another process got there first
            if not (root / probe).exists():
                raise
    return root


def _check_header(path: str, package: str) -> None:
    if not Path(path).exists():
        raise PclUnavailable(f"{path} missing (package {package}): {HINT}")


class PclReference:
    """The built pcl_ref program; see the module docstring."""

    _built: dict[Path, PclReference] = {}

    def __init__(self, exe: Path, build_s: float = 0.0):
        self.exe = Path(exe)
        self.build_s = build_s  # seconds spent compiling in this process (0 when cached)

    @classmethod
    def build(cls) -> PclReference:
        libs = _find_libs()
        cxx = shutil.which("g++")
        if not cxx:
            raise PclUnavailable(f"g++ missing: {HINT}")
        _check_header("/usr/include/eigen3/Eigen/Core", "libeigen3-dev")
        _check_header("/usr/include/boost/preprocessor.hpp", "libboost-dev")
        version = _dpkg_version(f"libpcl-common{PCL_SO_VERSION}")
        compiler = subprocess.run([cxx, "--version"], capture_output=True, text=True, timeout=30).stdout
        key = hashlib.sha256(
            "\0".join([SOURCE.read_text(), *CXXFLAGS, compiler, version, *map(str, libs)]).encode()
        ).hexdigest()[:16]
        final = _cache_root() / key
        exe = final / "pcl_ref"
        if exe in cls._built:
            return cls._built[exe]
        build_s = 0.0
        if not exe.exists():
            pcl_root = _unpacked_deb("libpcl-dev", version, f"usr/include/pcl-{PCL_SO_VERSION}/pcl/pcl_base.h")
            flann_root = _unpacked_deb("libflann-dev", "", "usr/include/flann/util/params.h")
            t0 = time.monotonic()
            final.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{key}."))
            try:
                cmd = [
                    cxx, *CXXFLAGS, "-o", str(tmp / "pcl_ref"), str(SOURCE),
                    "-I", str(pcl_root / f"usr/include/pcl-{PCL_SO_VERSION}"),
                    "-I", "/usr/include/eigen3",
                    "-I", str(flann_root / "usr/include"),
                    *map(str, libs),
                ]  # fmt: skip
                out = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
                if out.returncode != 0:
                    first = next((ln for ln in out.stderr.splitlines() if "error" in ln), out.stderr[-300:])
                    raise PclUnavailable(f"compiling pcl_ref.cpp failed: {first.strip()}")
                tmp.chmod(0o755)  # mkdtemp made it private
                try:
                    tmp.rename(final)
                except OSError:  # another process renamed its build into place first
                    if not exe.exists():
                        raise
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
            build_s = time.monotonic() - t0
        ref = cls._built[exe] = cls(exe, build_s)
        return ref

    # ---- running it ----------------------------------------------------------------------------------
    def _run(self, stage: str, points, args: dict, timeout: float, files: dict | None = None):
        pts = np.ascontiguousarray(np.asarray(points, dtype="<f4"))
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must be (N, 3), got {pts.shape}")
        with tempfile.TemporaryDirectory(prefix="pcl-ref-") as tmp:
            pts.tofile(Path(tmp) / "in.f32")
            argv = [str(self.exe), stage, f"in={tmp}/in.f32", f"out={tmp}"]
            for name, arr in (files or {}).items():
                arr = np.ascontiguousarray(np.asarray(arr, dtype="<f4"))
                if arr.shape != pts.shape:
                    raise ValueError(f"{name} must be {pts.shape}, got {arr.shape}")
                arr.tofile(Path(tmp) / f"{name}.in.f32")
                argv.append(f"{name}={tmp}/{name}.in.f32")
            argv += [f"{k}={v}" for k, v in args.items() if v is not None]
            env = dict(os.environ, OMP_NUM_THREADS="1")
            try:
                proc = subprocess.run(argv, capture_output=True, text=True, timeout=timeout, env=env)
            except subprocess.TimeoutExpired:
                hint = (
                    " (PCL's ESFEstimation samples point triples until 20000 have a non-degenerate triangle and"
                    " never gives up: fewer than 3 points, fewer than 3 distinct points or exactly collinear"
                    " points make it loop forever)"
                    if stage in ("esf", "pipeline")
                    else ""
                )
                raise PclTimeout(f"pcl_ref {stage} on {len(pts)} points did not finish within {timeout:g} s{hint}")
            lines = proc.stdout.strip().splitlines()
            try:
                result = json.loads(lines[-1])
            except (IndexError, json.JSONDecodeError):
                raise PclError(
                    f"pcl_ref {stage} exited {proc.returncode} without a result: {proc.stderr.strip()[-500:]}"
                ) from None
            if not result.get("ok"):
                raise PclError(f"pcl_ref {stage}: {result.get('error')}")
            outputs = {
                name: np.fromfile(Path(tmp) / f"{name}.f32", dtype="<f4").reshape(shape)
                for name, shape in result["outputs"].items()
            }
        return outputs, result["ms"], result.get("info", {})

    def stage(self, name: str, points, *, repeat: int = 1, timeout: float = 60.0, **params) -> StageResult:
        """Run one PCL stage; params: sor k, std_mul | voxel leaf | normals radius, viewpoint |
        vfh radius=0.03, viewpoint, normals=None | esf seed=None."""
        if name not in STAGES:
            raise ValueError(f"unknown stage {name!r}; one of {', '.join(STAGES)}")
        allowed = {
            "sor": {"k", "std_mul"},
            "voxel": {"leaf"},
            "normals": {"radius", "viewpoint"},
            "vfh": {"radius", "viewpoint", "normals"},
            "esf": {"seed"},
        }[name]
        if unknown := set(params) - allowed:
            raise TypeError(f"stage {name!r} takes {sorted(allowed)}, not {sorted(unknown)}")
        required = {"sor": {"k", "std_mul"}, "voxel": {"leaf"}, "normals": {"radius"}}.get(name, set())
        if missing := required - set(params):
            raise TypeError(f"stage {name!r} needs {sorted(missing)}")
        args: dict = {"repeat": int(repeat)}
        files = {}
        if name == "sor":
            args |= {"k": int(params["k"]), "std_mul": repr(float(params["std_mul"]))}
        elif name == "voxel":
            args["leaf"] = repr(float(params["leaf"]))
        elif name in ("normals", "vfh"):
            args["radius"] = repr(float(params.get("radius", 0.03)))
            args["vp"] = _vp(params.get("viewpoint", (0.0, 0.0, 0.0)))
            if params.get("normals") is not None:
                files["normals"] = params["normals"]
        elif name == "esf":
            args["seed"] = _seed(params.get("seed"))
        outputs, times, info = self._run(name, points, args, timeout, files)
        main = {"vfh": "total"}.get(name, name)
        extra = {k: v for k, v in outputs.items() if k != name}
        return StageResult(name, outputs[name], statistics.median(times[main]), times, extra, info)

    def pipeline(
        self, points, *, k: int, std_mul: float, leaf: float, radius: float, viewpoint=(0.0, 0.0, 0.0),
        seed: int | None = None, repeat: int = 1, timeout: float = 120.0,
    ) -> PipelineResult:  # fmt: skip
        """sor -> voxel -> zero-mean -> normals + VFH (NaN normals dropped) and ESF, as in the seed paper.
        The viewpoint is taken in the zero-mean frame (PCL gets it as given)."""
        args = {
            "k": int(k), "std_mul": repr(float(std_mul)), "leaf": repr(float(leaf)),
            "radius": repr(float(radius)), "vp": _vp(viewpoint), "seed": _seed(seed), "repeat": int(repeat),
        }  # fmt: skip
        outputs, times, info = self._run("pipeline", points, args, timeout)
        times["normals_vfh"] = times.pop("total")  # the program's "total" is normals + NaN filter + VFH
        parts = ("sor", "voxel", "demean", "normals_vfh", "esf")
        times["total"] = [sum(rep) for rep in zip(*(times[p] for p in parts))]
        ms = {p: statistics.median(v) for p, v in times.items()}
        return PipelineResult(outputs, ms, times, info)


def reference_for_tests() -> PclReference:
    """The reference for a test: built, or the test fails when we are root with apt-get (scripts/setup.sh test
    should have installed PCL) and skips, with the reason, otherwise."""
    import pytest

    try:
        return PclReference.build()
    except PclUnavailable as e:
        if os.geteuid() == 0 and shutil.which("apt-get"):
            pytest.fail(f"PCL reference unavailable although we are root with apt-get: {e}")
        pytest.skip(f"PCL reference unavailable: {e}")


def _vp(viewpoint) -> str:
    v = [float(x) for x in viewpoint]
    if len(v) != 3:
        raise ValueError(f"viewpoint must have 3 numbers, got {viewpoint!r}")
    return ",".join(repr(x) for x in v)


def _seed(seed) -> str | None:
    if seed is None:
        return None
    seed = int(seed)
    if not 0 <= seed < 2**32:
        raise ValueError(f"seed must fit in an unsigned int (what PCL passes to srand), got {seed}")
    return str(seed)


if __name__ == "__main__":  # python -m tests.pcl: build and say where
    try:
        r = PclReference.build()
    except PclUnavailable as e:
        sys.exit(f"PCL reference unavailable: {e}")
    print(r.exe)
