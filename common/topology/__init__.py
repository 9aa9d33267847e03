"""Topology coordinates of the human-cloth relationship: markers in, writhe/center/density out.

How far a T-shirt is on is measured by how much its openings twist around the wearer's limbs
(Ho & Komura 2009, "Character motion synthesis by topology coordinates"; Tamei et al. 2011;
Koganti et al., IROS 2015, section III-B). This package is the simulator's task state and
reward, the estimator's pose space and the learner's reward, so the same functions serve
simulated ground truth and real motion capture.

Gauss linking integral (GLI) of two curves g1, g2 (seed, eq. 1):

    GLI(g1, g2) = 1/(4 pi) int int (g1 - g2) . (dg1 x dg2) / |g1 - g2|^3

For two closed curves it is their (integer) linking number; for open curves it measures how
much they twist around each other. It is symmetric, GLI(a, b) = GLI(b, a), flips sign when
either curve is reversed or the scene is mirrored, and is invariant under rigid motion and
scale. For polylines it is the sum of a *writhe matrix* T, T_ij = GLI(segment i of a,
segment j of b) (Ho & Komura 2009, sec. 4), each entry computed exactly:

* Straight segments a: P_i -> P_i+1 and b: Q_j -> Q_j+1. With D = Q - P over the corners,
  (g1 - g2) . (a x b) = -det[a, b, D_ij] is constant over the pair, so
  T_ij = -sign(det[a, b, Q_j - P_i]) * Omega_ij / (4 pi), where Omega_ij >= 0 is the solid
  angle that the parallelogram {Q - P} (corners A = Q_j - P_i, B = Q_j+1 - P_i,
  C = Q_j+1 - P_i+1, E = Q_j - P_i+1) subtends at the origin. This is the solid-angle closed
  form of Klenin & Langowski 2000 (their method 1a, used by Ho & Komura), which sums four
  arcsines of normalised cross products; :func:`gli_segment_pair` implements it literally and
  is the test and benchmark reference.
* The vectorised path evaluates the same solid angle as two triangles (A, B, C) and (A, C, E)
  with the formula of Van Oosterom & Strackee 1983, tan(Omega_t / 2) = det[A, B, C] /
  (1 + A.B + A.C + B.C) for unit vectors, and adds the two half-angles as complex phases so
  that one arctan2 per pair remains:
  Omega = 2 atan2(n1 d2 + n2 d1, d1 d2 - n1 n2). Because the parallelogram is planar,
  det[A, B, C] = det[A, C, E] = det[a, b, A] / (|A||B||C|) resp. / (|A||C||E|), so one
  determinant per pair (a 6-vector Plucker product, computed as a matrix product) serves both.
* Degenerate pairs give exactly 0 and never NaN: coplanar quadruples, which include parallel
  segments, touching or intersecting segments and zero-length segments, are detected by
  |det[a, b, A]| <= 1e-12 |a| |b| L, L the extent of the scene (both curves centred and
  scaled to unit size first); corner vectors of zero length get a tiny floor (1e-30 L) on
  their length, so nothing overflows.

Topology coordinates (Ho & Komura 2009; Koganti 2015: "writhe w, center c = [c1 c2] and
density d"), from T with |T| as weights (see :func:`topology_coordinates` for the formulas).

Marker layout (17 markers, order fixed by the constants below; the simulator places its
sites exactly there and real motion capture labels its markers the same way):

* 0-5 ``COLLAR``: six points on the collar opening's edge, evenly spaced, in order around
  it, as a closed loop.
* 6-8 ``LEFT_SLEEVE`` and 9-11 ``RIGHT_SLEEVE``: three points on each sleeve's cuff opening,
  in order around it, each a closed triangle.
* 12-16 ``MANNEQUIN``: ``HEAD_TOP`` (top of the head, on the head's axis), ``LEFT_SHOULDER``
  and ``RIGHT_SHOULDER`` (the shoulder joint centres), ``LEFT_WRIST`` and ``RIGHT_WRIST``
  (the wrist joint centres).

The four body lines run in the dressing direction, the way the garment travels along them:

* head line   HEAD_TOP -> NECK, with NECK = (LEFT_SHOULDER + RIGHT_SHOULDER) / 2;
* body line   NECK -> WAIST, with WAIST = NECK - 2 (HEAD_TOP - NECK)_perp, where _perp drops
  the component along the shoulder axis (a torso twice as long as the head line, hanging
  straight down from the shoulders' midpoint, square to the shoulder line);
* arm lines   LEFT_WRIST -> LEFT_SHOULDER and RIGHT_WRIST -> RIGHT_SHOULDER.

Why shoulders and not a neck and a waist marker: the shirt goes on with the arms raised, and
a line from the neck to a raised wrist leaves the upper arm, and so the sleeve, by about a
shoulder's width; the arm lines must end at the shoulders. The neck is exactly the shoulders'
midpoint; only the waist is derived, and only the collar-body topology (has the collar come
down past the neck) uses it.

Orientation: each opening's markers go counter-clockwise about its line's direction (right
handed: seen from where the line points to, e.g. from the waist looking up at the collar, or
from the shoulder looking back at the cuff; i.e. the collar runs clockwise seen from above).
Then an opening threaded onto its line has writhe near +1, at the line's start +0.5, and
before it about 0. Markers in the other order give the same values with the sign flipped.

Each body line is split into ``LIMB_SUBDIVISIONS`` equal segments (exact for the writhe, as
the GLI is additive and the line straight) so that the center along it has resolution.

The 12-D pose vector (Koganti 2015): for each topology in ``TOPOLOGY_NAMES`` (collar-head,
collar-body, left sleeve-left arm, right sleeve-right arm) the triple (writhe, center on the
cloth curve, center on the body curve); ``POSE_NAMES`` spells all twelve. A body-line
center is the fraction of the line, from its start (head top, neck, wrist) to its end, where
the twist is concentrated.

Modules (every public name is importable from ``common.topology`` itself): ``layout`` the
marker indices and names, the pose vector's names and :class:`TopologyInputError`;
``coordinates`` the GLI, writhe matrix and topology coordinates; ``pose`` the body lines and
the 12-D pose vector; ``reward`` :class:`TopologyReward`; ``_kernels`` the private input
checks and the vectorised writhe-matrix kernel.
"""

from __future__ import annotations

from .coordinates import TopologyCoordinates, gli, gli_segment_pair, topology_coordinates, writhe_matrix
from .layout import (
    BODY_LINE_NAMES,
    COLLAR,
    HEAD_TOP,
    LEFT_SHOULDER,
    LEFT_SLEEVE,
    LEFT_WRIST,
    LIMB_SUBDIVISIONS,
    MANNEQUIN,
    MARKER_NAMES,
    N_MARKERS,
    POSE_DIM,
    POSE_GROUPS,
    POSE_NAMES,
    RIGHT_SHOULDER,
    RIGHT_SLEEVE,
    RIGHT_WRIST,
    TOPOLOGY_NAMES,
    TORSO_TO_HEAD,
    TopologyInputError,
)
from .pose import _pose_plan, body_lines, pose_vector, pose_vector_from_curves
from .reward import TopologyReward

# _pose_plan is private but benchmarks/topology.py reads tp._pose_plan(...).n_pairs; TORSO_TO_HEAD was a
# public module constant outside __all__: both stay reachable here as before the split.

__all__ = [
    "BODY_LINE_NAMES",
    "COLLAR",
    "HEAD_TOP",
    "LEFT_SHOULDER",
    "LEFT_SLEEVE",
    "LEFT_WRIST",
    "LIMB_SUBDIVISIONS",
    "MANNEQUIN",
    "MARKER_NAMES",
    "N_MARKERS",
    "POSE_DIM",
    "POSE_GROUPS",
    "POSE_NAMES",
    "RIGHT_SHOULDER",
    "RIGHT_SLEEVE",
    "RIGHT_WRIST",
    "TOPOLOGY_NAMES",
    "TopologyCoordinates",
    "TopologyInputError",
    "TopologyReward",
    "body_lines",
    "gli",
    "gli_segment_pair",
    "pose_vector",
    "pose_vector_from_curves",
    "topology_coordinates",
    "writhe_matrix",
]
