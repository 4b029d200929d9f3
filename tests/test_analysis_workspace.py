"""Tool-point workspace (Figure 2.6) and arm outlines."""

import math
from itertools import product

import numpy as np
import pytest
from scipy.optimize import minimize

from components.analysis import workspace as wsmod
from components.analysis.workspace import (
    arm_outline,
    joint_limits,
    points_in_polygon,
    stroke_limits,
    tool_workspace,
    tool_xy,
)
from components.errors import InputRangeError
from components.mechanics import tool_point
from components.mechanics.kinematics import joint_maps, kinematic_model, tool_kernel
from components.parameters.mechanics import ArmParams

PARAMS = ArmParams()
KM = kinematic_model(PARAMS)


@pytest.fixture(scope="module")
def ws():
    return tool_workspace()


def _extreme(f, levels=(0.1, 0.5, 0.9)):
    """Global minimum of ``f(tool x, tool y)`` over the stroke box, multi-start L-BFGS-B."""
    bounds = stroke_limits()
    best = math.inf
    for frac in product(levels, repeat=4):
        x0 = [lo + a * (hi - lo) for a, (lo, hi) in zip(frac, bounds, strict=True)]
        r = minimize(lambda x: f(*tool_kernel(KM, *x, 0, 0, 0, 0)[:2]), x0, method="L-BFGS-B",
                     bounds=bounds)
        best = min(best, r.fun)
    return best


# --------------------------------------------------------------------------- extents
def test_stroke_limits_are_the_end_stops():
    assert stroke_limits() == ((0.0, 0.80), (0.0, 0.583), (0.0, 1.068), (0.0, 0.872))


def test_joint_limits_match_the_stroke_maps():
    jl = joint_limits()
    assert jl[2] == pytest.approx((2.0, 3.068))                     # eq. A.23
    for i, idx in enumerate((0, 3, 6, 7)):
        ends = [joint_maps(KM, *[s if k == i else 0.0 for k in range(4)])[idx]
                for s in stroke_limits()[i]]
        assert jl[i] == pytest.approx((min(ends), max(ends)), abs=1e-9)


def test_extents_plausible_against_figure_2_6(ws):
    # Figure 2.6 axes: horizontal -4..6 m, vertical -6..6 m
    assert -4.0 < ws.x_min < -2.0
    assert 5.5 < ws.x_max < 6.5
    assert -6.5 < ws.y_min < -5.5
    assert 4.5 < ws.y_max < 6.0
    assert ws.height == ws.y_max and ws.depth == -ws.y_min
    g = PARAMS.geometry
    assert ws.x_max <= ws.reach <= g.O0O1 + g.O2O3_min + g.stroke_extender + g.O3O4
    assert 50.0 < ws.area < 70.0


def test_extents_against_optimisation(ws):
    tol = 5e-3
    assert ws.x_min == pytest.approx(_extreme(lambda x, y: x), abs=tol)
    assert ws.x_max == pytest.approx(-_extreme(lambda x, y: -x), abs=tol)
    assert ws.y_min == pytest.approx(_extreme(lambda x, y: y), abs=tol)
    assert ws.y_max == pytest.approx(-_extreme(lambda x, y: -y), abs=tol)
    assert ws.reach == pytest.approx(-_extreme(lambda x, y: -math.hypot(x, y)), abs=tol)


def test_boundary_encloses_all_samples(ws):
    assert ws.contains(ws.samples).all()
    rng = np.random.default_rng(123)
    lo, hi = np.array(stroke_limits()).T
    extra = np.array([tool_kernel(KM, *s, 0, 0, 0, 0)[:2]
                      for s in rng.uniform(lo, hi, size=(20000, 4))])
    assert ws.contains(extra).all()
    # the boundary box is the extents box, to a cell
    assert ws.boundary[:, 0].min() == pytest.approx(ws.x_min, abs=ws.cell)
    assert ws.boundary[:, 1].max() == pytest.approx(ws.y_max, abs=ws.cell)


def _distance_to_reachable(p):
    return math.sqrt(_extreme(lambda x, y: (x - p[0]) ** 2 + (y - p[1]) ** 2, (0.25, 0.75)))


def test_boundary_is_tight(ws):
    """Just inside the boundary is reachable, two cells outside is not (by optimisation)."""
    b = ws.boundary[:-1]
    nxt = np.roll(b, -1, axis=0)
    mid = 0.5 * (b + nxt)
    t = nxt - b
    normal = np.c_[t[:, 1], -t[:, 0]] / np.hypot(t[:, 0], t[:, 1])[:, None]   # CCW: right
    assert not ws.contains(mid + 2 * ws.cell * normal).any()
    assert ws.contains(mid - 0.5 * ws.cell * normal).all()
    for k in np.linspace(0, len(mid) - 1, 7).astype(int):
        assert _distance_to_reachable(mid[k] - 0.5 * ws.cell * normal[k]) < 1.5 * ws.cell
        assert _distance_to_reachable(mid[k] + 2.0 * ws.cell * normal[k]) > 0.5 * ws.cell
    coarse = tool_workspace(n_grid=2, n_random=0, cell=0.05)
    assert coarse.area == pytest.approx(ws.area, rel=0.015)
    assert coarse.area > ws.area                                   # occupied cells overestimate


def test_boundary_closed_anticlockwise_and_area(ws):
    b = ws.boundary
    assert np.array_equal(b[0], b[-1])
    x, y = b[:-1, 0], b[:-1, 1]
    area = 0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    assert area == pytest.approx(ws.area) and area > 0
    assert np.all(np.isfinite(b))


def test_samples_reproducible_and_counted():
    a = tool_workspace(n_grid=2, n_random=10, seed=4, cell=0.1)
    b = tool_workspace(n_grid=2, n_random=10, seed=4, cell=0.1)
    c = tool_workspace(n_grid=2, n_random=10, seed=5, cell=0.1)
    assert a.strokes.shape == (16 + 10, 4) and a.samples.shape == (26, 2)
    assert np.array_equal(a.strokes, b.strokes)
    assert not np.array_equal(a.strokes[16:], c.strokes[16:])
    assert np.array_equal(a.strokes[:16], c.strokes[:16])


@pytest.mark.parametrize("kwargs, word", [
    ({"n_grid": 1}, "n_grid"), ({"n_grid": 2.0}, "n_grid"), ({"n_random": -1}, "n_random"),
    ({"cell": 0.0}, "cell"), ({"cell": 1.0}, "cell"), ({"cell": math.nan}, "cell"),
])
def test_tool_workspace_bad_input(kwargs, word):
    with pytest.raises(InputRangeError, match=word):
        tool_workspace(**kwargs)


# --------------------------------------------------------------------------- tool point / arm
@pytest.mark.parametrize("x", [(0.1, 0.05, 0.02, 0.3), (0.1, 0.5, 0.02, 0.3),
                               (0.8, 0.0, 1.068, 0.872), (0.4, 0.3, 0.5, 0.0)])
def test_tool_point_of_a_configuration(x):
    ref = tool_point(x)[:2]
    assert arm_outline(x)[-1] == pytest.approx(ref, abs=1e-12)
    q = joint_maps(KM, *x)
    assert np.array(tool_xy(KM, q[0], q[3], q[6], q[7])) == pytest.approx(ref, abs=1e-12)


def test_workspace_samples_are_tool_points(ws):
    for k in (0, 1000, len(ws.strokes) - 1):
        assert ws.samples[k] == pytest.approx(tool_point(ws.strokes[k])[:2], abs=1e-12)


def test_arm_outline_link_lengths():
    x = (0.1, 0.275, 0.02, 0.3)
    o = arm_outline(x)
    g = PARAMS.geometry
    assert o.shape == (5, 2)
    assert np.array_equal(o[0], [0.0, 0.0])
    assert np.linalg.norm(o[1]) == pytest.approx(g.O0O1)             # a1, Table 2.1
    assert np.array_equal(o[1], o[2])                                 # frame 2 at O1
    assert np.linalg.norm(o[3] - o[2]) == pytest.approx(g.O2O3_min + x[2])   # d3
    assert np.linalg.norm(o[4] - o[3]) == pytest.approx(g.O3O4)


def test_arm_outline_bad_stroke():
    with pytest.raises(InputRangeError, match="dipper"):
        arm_outline((0.1, 0.9, 0.02, 0.3))


# --------------------------------------------------------------------------- geometry helpers
def test_points_in_polygon_non_convex():
    ell = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2], [0, 0]], dtype=float)
    pts = [[0.5, 0.5], [1.5, 0.5], [0.5, 1.5], [1.5, 1.5], [-0.1, 0.5], [2.5, 0.5]]
    assert points_in_polygon(pts, ell).tolist() == [True, True, True, False, False, False]
    assert points_in_polygon(pts, ell[:-1]).tolist() == [True, True, True, False, False, False]


def test_contour_of_synthetic_masks():
    rect = np.zeros((6, 7), dtype=bool)
    rect[1:4, 2:6] = True
    c = wsmod._outer_contour(rect)
    assert len(c) == 4 and wsmod._signed_area(c) == 12.0
    # two cells touching at a corner form one loop (8-connectivity)
    diag = np.zeros((4, 4), dtype=bool)
    diag[1, 1] = diag[2, 2] = True
    assert wsmod._signed_area(wsmod._outer_contour(diag)) == 2.0
    # a notched shape: contour encloses exactly the occupied cell centres
    rng = np.random.default_rng(0)
    blob = np.zeros((30, 30), dtype=bool)
    yy, xx = np.mgrid[:30, :30]
    blob[(xx - 15) ** 2 + (yy - 15) ** 2 < 100] = True
    blob[13:17, 15:] = False                                         # a slot into the disk
    c = wsmod._outer_contour(blob)
    centres = np.c_[xx.ravel() + 0.5, yy.ravel() + 0.5]
    assert np.array_equal(points_in_polygon(centres, c), blob.ravel())
    assert wsmod._signed_area(c) == blob.sum()
    jitter = centres[blob.ravel()] + rng.uniform(-0.49, 0.49, size=(blob.sum(), 2))
    assert points_in_polygon(jitter, c).all()


# --------------------------------------------------------------------------- cosim layer
def test_boundary_contains_samples_matplotlib(ws):
    from matplotlib.path import Path

    assert Path(ws.boundary).contains_points(ws.samples).all()


def test_plot_workspace_writes_png(ws, tmp_path):
    from cosim.apps.analysis.workspace import HOLD_CONFIGURATIONS, plot_workspace

    assert HOLD_CONFIGURATIONS[1] == (0.1, 0.275, 0.02, 0.3)
    tool = np.array([tool_point((0.1, xd, 0.02, 0.3))[:2] for xd in np.linspace(0.05, 0.5, 20)])
    out = plot_workspace(ws, tmp_path / "w" / "ws.png", tool_path=(tool[:, 0], tool[:, 1]))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 10_000
    with pytest.raises(InputRangeError, match="tool_path"):
        plot_workspace(ws, tmp_path / "bad.png", tool_path=([0.0, 1.0], [0.0]))
    with pytest.raises(InputRangeError, match="bucket"):
        plot_workspace(ws, tmp_path / "bad.png", configurations=[(0.1, 0.2, 0.02, 1.5)])
    assert not (tmp_path / "bad.png").exists()
