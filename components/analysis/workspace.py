"""Tool-point workspace of the backhoe arm (Figure 2.6, Figure 5.1).

The reachable set of the tool point O4 in the base frame is the image of the box of cylinder
strokes between the end stops, ``0 <= x_i <= ArmParams.stop_upper[i]`` (Table A.1 strokes, the
boom stopped at 0.80 m before its linkage singularity, :class:`EndStopParams`). The valid range
of the kinematics is 10 mm wider on each side (the end-stop penetration margin); that margin is
not physical travel and is not used here.

Method. Every joint coordinate depends on one stroke only (eqs. A.16-A.28), so the stroke box
maps onto the box ``J`` of joint intervals, and the workspace is the image of ``J`` under the
planar tool-point formula of Table 2.1 (eq. 2.4, as in
:func:`components.mechanics.kinematics.tool_kernel`). The boundary of the image of a box lies in
the image of the points where the map restricted to an open cell of the box (interior, 3-faces,
2-faces, ...) has rank < 2. For this arm the interior and every 3-face keep rank 2:

- with the dipper angle and the extender both free (the interior, and the 3-faces with the boom
  or the bucket fixed), the columns ``d/d theta2`` (perpendicular to O1O4) and ``d/d d3``
  (along the extender) are parallel only if O1O4 is perpendicular to the extender, which needs
  ``|O3O4| >= d3 >= 2 m`` (0.90 m available);
- dipper fixed: the ``d3`` column (along the extender) and the ``theta4`` column
  (perpendicular to O3O4) are parallel only with O3O4 perpendicular to the extender,
  ``theta4 = 0`` (``pi`` is outside the bucket range); the boom column (perpendicular to O0O4)
  joins them only if O0O4 is perpendicular to the extender too, i.e.
  ``sin theta2 = -d3/|O0O1| <= -0.84``, while ``theta2 >= -52.6 deg`` (``sin >= -0.79``);
- extender fixed: rank 1 needs O0, O1, O3, O4 collinear, i.e. ``theta2 = +-90 deg``, outside the
  dipper range (-52.6..60.9 deg).

So the boundary lies in the image of the 24 two-dimensional faces of ``J``. These are sampled
densely (image spacing at most half a cell, from the lever arm bounds), rasterised on a square
occupancy grid of ``cell`` (default 2.5 cm) together with the stroke samples, the holes filled
(:func:`scipy.ndimage.binary_fill_holes`), and the outer crack-following contour of the
occupied cells traced. The boundary is that contour: a closed staircase polygon that encloses
every sample and every occupied cell, so its area is the occupied-cell area; that overestimates
the true area by about half a cell times the perimeter (61.8 / 61.3 / 61.1 m^2 with 5 / 2.5 /
1.25 cm cells).

Comparison with the thesis. The text gives no numbers, only the axes of Figure 2.6 (Monte-Carlo
boundary points, horizontal -4..6 m, vertical -6..6 m) and of Figure 5.1 (-5..10 m by -4..6 m).
With the default parameters the extents are x -2.91..6.19 m, y -6.11..5.46 m, reach 6.19 m (at
the horizontal extreme) and area 61.3 m^2: the workspace lies inside the Figure 2.6 box except
about 0.2 m beyond its right edge and 0.1 m below its lower edge (the printed limits may be
rounded, and random sampling under-samples the extremes). Figure 5.1's lower limit of -4 m cuts
our workspace at -6.1 m, so that figure is either cropped or drawn in another frame; the text
does not say. O0 is the boom pivot, about 1 m above the ground in the scenarios
(:class:`~components.parameters.mechanics.ChainParams`), so the depth below O0 is not the
digging depth below ground.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass
from itertools import combinations, product

import numpy as np
from scipy import ndimage

from ..errors import InputRangeError
from ..mechanics.kinematics import (
    KinematicModel,
    dh_transforms,
    joint_maps,
    kinematic_model,
    stroke_to_joint,
    tool_kernel,
)
from ..parameters.mechanics import ArmParams

_JOINT_INDEX = (0, 3, 6, 7)
"""Positions of theta1, theta2, d3, theta4 in the tuple returned by ``joint_maps``."""


@dataclass(frozen=True)
class Workspace:
    """Reachable tool points of the arm (Figure 2.6).

    Attributes
    ----------
    strokes : (N, 4) sampled strokes (m): the regular grid, then the random samples
    samples : (N, 2) tool point O4 at those strokes in the base frame (m)
    boundary : (M, 2) outer boundary, closed (last point = first), anti-clockwise (m)
    cell : occupancy grid cell (m)
    stroke_limits : ((lo, hi),) * 4 stroke intervals used (m), boom..bucket
    joint_limits : ((lo, hi),) * 4 joint intervals (rad, rad, m, rad)
    x_min, x_max, y_min, y_max : extents of the reachable set (m)
    reach : largest distance of the tool point from O0 (m)
    height : largest height above O0 (m), ``y_max``
    depth : largest depth below O0 (m), ``-y_min``
    area : area enclosed by ``boundary`` (m^2)
    """

    strokes: np.ndarray
    samples: np.ndarray
    boundary: np.ndarray
    cell: float
    stroke_limits: tuple
    joint_limits: tuple
    x_min: float
    x_max: float
    y_min: float
    y_max: float
    reach: float
    height: float
    depth: float
    area: float

    def contains(self, points) -> np.ndarray:
        """True for points (m) inside :attr:`boundary`, see :func:`points_in_polygon`."""
        return points_in_polygon(points, self.boundary)


# --------------------------------------------------------------------------- kinematics helpers
def stroke_limits(params: ArmParams | None = None) -> tuple[tuple[float, float], ...]:
    """Physical stroke intervals (m) between the end stops, boom..bucket (EndStopParams)."""
    p = params or ArmParams()
    return tuple((p.end_stops.lower, hi) for hi in p.stop_upper)


def joint_limits(params: ArmParams | None = None, n: int = 401) -> tuple[tuple[float, float], ...]:
    """Joint intervals ``(theta1, theta2, d3, theta4)`` (rad, rad, m, rad) over the strokes.

    Each joint is tabulated on ``n`` strokes of its own cylinder (eqs. A.17, A.20, A.23, A.24), so
    the interval is right even where a map is not monotonic.
    """
    p = params or ArmParams()
    km = kinematic_model(p)
    out = []
    for i, (lo, hi) in enumerate(stroke_limits(p)):
        vals = [joint_maps(km, *[s if k == i else 0.0 for k in range(4)])[_JOINT_INDEX[i]]
                for s in np.linspace(lo, hi, n)]
        out.append((float(min(vals)), float(max(vals))))
    return tuple(out)


def tool_xy(km: KinematicModel, th1, th2, d3, th4) -> tuple[np.ndarray, np.ndarray]:
    """Tool point O4 ``(x, y)`` (m) from joint coordinates, vectorised (Table 2.1, eq. 2.4).

    The position part of :func:`components.mechanics.kinematics.tool_kernel`:
    ``O4 = a1 e1 - d3 n2 + a4 e4`` with ``e_k = (cos phi_k, sin phi_k)``.
    """
    p2 = th1 + th2
    p4 = p2 + th4
    x = km.a1 * np.cos(th1) + d3 * np.sin(p2) + km.a4 * np.cos(p4)
    y = km.a1 * np.sin(th1) - d3 * np.cos(p2) + km.a4 * np.sin(p4)
    return x, y


def arm_outline(x, params: ArmParams | None = None) -> np.ndarray:
    """Joint origins O0..O4 (m) in the base frame for drawing the arm at strokes ``x`` (m).

    Returns
    -------
    numpy.ndarray
        Shape (5, 2): O0 (boom pivot, the origin), O1 (dipper pivot), O2 (= O1: frame 2 only
        turns the axes, Table 2.1), O3 (extender end, bucket pivot), O4 (tool point); the
        origins of the transforms of :func:`~components.mechanics.kinematics.dh_transforms`.

    Raises
    ------
    InputRangeError
        For strokes outside the valid range, naming the cylinder.
    """
    frames = dh_transforms(stroke_to_joint(x, params), params)
    return np.vstack([np.zeros(2)] + [t[:2, 3] for t in frames])


# --------------------------------------------------------------------------- sampling
def _face_points(km: KinematicModel, jlim, cell: float):
    """Yield tool points ``(x, y)`` of the 24 two-dimensional faces of the joint box."""
    d3_max = jlim[2][1]
    lever = (km.a1 + d3_max + abs(km.a4), d3_max + abs(km.a4), 1.0, abs(km.a4))
    counts = [max(2, math.ceil((hi - lo) * r / (0.5 * cell)) + 1)
              for (lo, hi), r in zip(jlim, lever, strict=True)]
    for i, j in combinations(range(4), 2):
        fixed = [k for k in range(4) if k not in (i, j)]
        gi = np.linspace(*jlim[i], counts[i])[:, None]
        gj = np.linspace(*jlim[j], counts[j])[None, :]
        for ends in product((0, 1), repeat=2):
            q = [None] * 4
            q[i], q[j] = gi, gj
            for k, e in zip(fixed, ends, strict=True):
                q[k] = jlim[k][e]
            x, y = tool_xy(km, *q)
            yield x.ravel(), y.ravel()


def _stroke_samples(limits, n_grid: int, n_random: int, seed) -> np.ndarray:
    grid = np.array(list(product(*[np.linspace(lo, hi, n_grid) for lo, hi in limits])))
    rng = np.random.default_rng(seed)
    lo, hi = np.array(limits).T
    return np.vstack([grid, rng.uniform(lo, hi, size=(n_random, 4))])


# --------------------------------------------------------------------------- contour tracing
def _boundary_edges(mask: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Cell edges between occupied and free cells, oriented with the occupied cell on the left.

    Cell ``(r, c)`` spans corners ``(c, r)``..``(c + 1, r + 1)`` (x = column, y = row).
    """
    m = np.pad(mask, 1)
    core = m[1:-1, 1:-1]
    parts = []
    for free, edge in (
        (m[:-2, 1:-1], lambda r, c: (c, r, c + 1, r)),            # below free: bottom side
        (m[1:-1, 2:], lambda r, c: (c + 1, r, c + 1, r + 1)),     # right free
        (m[2:, 1:-1], lambda r, c: (c + 1, r + 1, c, r + 1)),     # above free: top side
        (m[1:-1, :-2], lambda r, c: (c, r + 1, c, r)),            # left free
    ):
        r, c = np.nonzero(core & ~free)
        parts.append(np.stack(edge(r, c), axis=1))
    return [tuple(e) for e in np.concatenate(parts).tolist()]


def _trace_loops(edges) -> list[np.ndarray]:
    """Chain oriented edges into closed loops of corners.

    Where two occupied cells touch only at a corner, the right-most turn is taken, which joins
    them (8-connected cells give one loop).
    """
    starts = defaultdict(list)
    for k, e in enumerate(edges):
        starts[e[:2]].append(k)
    used = [False] * len(edges)
    loops = []
    for first in range(len(edges)):
        k, loop = first, []
        while k is not None and not used[k]:
            used[k] = True
            x0, y0, x1, y1 = edges[k]
            loop.append((x0, y0))
            nxt = [e for e in starts[(x1, y1)] if not used[e]]
            # cross product of incoming and outgoing direction: negative = right turn
            k = min(nxt, key=lambda e: (x1 - x0) * (edges[e][3] - y1)
                    - (y1 - y0) * (edges[e][2] - x1), default=None)
        if loop:
            loops.append(np.array(loop, dtype=float))
    return loops


def _drop_collinear(loop: np.ndarray) -> np.ndarray:
    d_in = loop - np.roll(loop, 1, axis=0)
    d_out = np.roll(loop, -1, axis=0) - loop
    turn = d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0]
    return loop[turn != 0.0]


def _signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _outer_contour(mask: np.ndarray) -> np.ndarray:
    """Corners (column, row) of the largest anti-clockwise loop around the occupied cells."""
    loops = _trace_loops(_boundary_edges(mask))
    outer = max(loops, key=_signed_area)
    return _drop_collinear(outer)


def points_in_polygon(points, polygon) -> np.ndarray:
    """Even-odd point-in-polygon test (bool per point); ``polygon`` (M, 2), closed or not."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    poly = np.asarray(polygon, dtype=float)
    if len(poly) > 1 and np.array_equal(poly[0], poly[-1]):
        poly = poly[:-1]
    x, y = pts[:, 0], pts[:, 1]
    inside = np.zeros(len(pts), dtype=bool)
    xj, yj = poly[-1]
    for xi, yi in poly:
        crosses = (yi > y) != (yj > y)
        if crosses.any():
            xc = xi + (xj - xi) * (y[crosses] - yi) / (yj - yi)
            inside[crosses] ^= x[crosses] < xc
        xj, yj = xi, yi
    return inside


# --------------------------------------------------------------------------- public entry
def _check_int(value, what: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputRangeError(f"tool_workspace: {what} = {value!r} must be an integer "
                              f">= {minimum}")
    return int(value)


def tool_workspace(params: ArmParams | None = None, *, n_grid: int = 7, n_random: int = 5000,
                   seed=0, cell: float = 0.025) -> Workspace:
    """Reachable set of the tool point O4 between the end stops (Figure 2.6).

    Parameters
    ----------
    params : ArmParams, optional
        Arm geometry and end stops.
    n_grid : int
        Strokes per cylinder of the regular sample grid (>= 2; ``n_grid**4`` samples).
    n_random : int
        Uniformly random stroke samples (>= 0) from ``numpy.random.default_rng(seed)``.
    seed : int or numpy.random.Generator or None
        Seed of the random samples.
    cell : float
        Occupancy grid cell (m), in [0.005, 0.2]; the boundary is accurate to one cell.

    Raises
    ------
    InputRangeError
        For a bad ``n_grid``, ``n_random`` or ``cell``, naming it.
    """
    p = params or ArmParams()
    n_grid = _check_int(n_grid, "n_grid", 2)
    n_random = _check_int(n_random, "n_random", 0)
    if not isinstance(cell, (int, float)) or not 0.005 <= cell <= 0.2:
        raise InputRangeError(f"tool_workspace: cell = {cell!r} m must be in [0.005, 0.2]")
    km = kinematic_model(p)
    limits = stroke_limits(p)
    jlim = joint_limits(p)
    strokes = _stroke_samples(limits, n_grid, n_random, seed)
    samples = np.array([tool_kernel(km, *s, 0.0, 0.0, 0.0, 0.0)[:2] for s in strokes])

    radius = km.a1 + jlim[2][1] + abs(km.a4)            # bound of |O0 O4|
    origin = -radius - 2.0 * cell
    size = math.ceil(2.0 * radius / cell) + 4
    mask = np.zeros((size, size), dtype=bool)
    lo_xy, hi_xy, reach = samples.min(axis=0), samples.max(axis=0), 0.0
    for x, y in [*_face_points(km, jlim, cell), (samples[:, 0], samples[:, 1])]:
        mask[((y - origin) // cell).astype(int), ((x - origin) // cell).astype(int)] = True
        lo_xy = np.minimum(lo_xy, (x.min(), y.min()))
        hi_xy = np.maximum(hi_xy, (x.max(), y.max()))
        reach = max(reach, float(np.hypot(x, y).max()))
    mask = ndimage.binary_fill_holes(mask)
    corners = _outer_contour(mask)
    boundary = origin + cell * corners
    boundary = np.vstack([boundary, boundary[:1]])
    return Workspace(
        strokes=strokes, samples=samples, boundary=boundary, cell=float(cell),
        stroke_limits=limits, joint_limits=jlim,
        x_min=float(lo_xy[0]), x_max=float(hi_xy[0]), y_min=float(lo_xy[1]),
        y_max=float(hi_xy[1]), reach=reach, height=float(hi_xy[1]), depth=float(-lo_xy[1]),
        area=_signed_area(boundary[:-1]),
    )
