"""Kinematics and dynamics of the arm against the thesis (Chapter 2, Appendix A) and physics."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from components.errors import InputRangeError, ParameterError
from components.mechanics import (
    bucket_angle_trig,
    coriolis_matrix_cylinder,
    dh_transforms,
    gravity_cylinder_forces,
    joint_space_dynamics,
    lever_arms,
    mass_matrix_cylinder,
    stroke_jacobian,
    stroke_to_joint,
    tool_jacobian,
    tool_point,
    velocity_forces_cylinder,
)
from components.mechanics.dynamics import (
    dynamic_model,
    potential_energy,
    terms,
    terms_reference,
)
from components.mechanics.kinematics import (
    bucket_angle_poly_a25,
    joint_maps,
    kinematic_model,
)
from components.parameters.mechanics import ArmParams, EndStopParams, GeometryParams

P = ArmParams()
LO = np.zeros(4)
HI = np.array(P.stop_upper)


def strokes():
    return st.tuples(*(st.floats(0.0, float(h)) for h in HI))


def grid(n=4):
    axes = [np.linspace(0.0, h, n) for h in HI]
    return [np.array(c) for c in itertools.product(*axes)]


# ------------------------------------------------------------------ kinematics
def test_printed_linkage_constants_within_rounding():
    km = kinematic_model(P)
    assert km.k1 == pytest.approx(2.67, rel=0.01)
    assert km.c1 == pytest.approx(1.32, rel=0.02)     # printed constant is rounded low
    assert km.psi1 == pytest.approx(1.57, abs=0.005)
    assert km.k2 == pytest.approx(1.61, rel=0.005)
    assert km.c2 == pytest.approx(0.85, rel=0.01)


@settings(max_examples=40, deadline=None)
@given(strokes())
def test_dh_transforms_match_planar_kinematics(x):
    """Tool point of the fast kernel equals T04 of Table 2.1 / eq. 2.3."""
    q = stroke_to_joint(x)
    T = dh_transforms(q)
    px, py, _, _ = tool_point(x)
    assert T[3][0, 3] == pytest.approx(px, abs=1e-12)
    assert T[3][1, 3] == pytest.approx(py, abs=1e-12)
    assert T[3][2, 3] == pytest.approx(0.0, abs=1e-12)     # planar arm
    # O1 and O3
    a1 = P.geometry.O0O1
    assert T[0][:2, 3] == pytest.approx([a1 * math.cos(q[0]), a1 * math.sin(q[0])])
    assert np.linalg.norm(T[2][:3, 3] - T[1][:3, 3]) == pytest.approx(q[2])


def test_stroke_maps_monotonic_and_signs():
    """Extending boom, dipper and bucket cylinders turns their joints clockwise (Figs A.17-A.19)."""
    xs = np.linspace(0.0, 1.0, 50)
    for i in (0, 1, 3):
        qs = [stroke_to_joint(np.where(np.arange(4) == i, s * HI, 0.2 * HI))[i] for s in xs]
        assert np.all(np.diff(qs) < 0)
    assert stroke_to_joint((0, 0, 0.5, 0))[2] == pytest.approx(2.5)   # eq. A.23


def test_bucket_trig_chain_against_a25_and_figure_a16():
    d = np.linspace(1.185, 1.30, 20)
    assert np.max(np.abs(bucket_angle_trig(d) - bucket_angle_poly_a25(d))) < 0.06
    # Figure A.16 axes: |EF| in [1.2, 2.0] m, theta4 in [-0.5, 2.5] rad
    d = np.linspace(1.2, 2.0, 50)
    th = bucket_angle_trig(d)
    assert th.min() > -0.5 and th.max() < 2.5
    assert np.all(np.diff(th) < 0)
    # a 5th-order least-squares fit of the chain reproduces the leading printed coefficients
    dd = np.linspace(1.185, 1.185 + 0.872, 200)
    c = np.polyfit(dd, bucket_angle_trig(dd), 5)
    assert c[:3] == pytest.approx([-10.9, 85.4, -270.0], rel=0.02)


def test_bucket_kernel_matches_trig_chain():
    km = kinematic_model(P)
    lo, hi = P.valid_range[3]
    xs = np.linspace(lo, hi, 997)
    fit = np.array([joint_maps(km, 0.1, 0.1, 0.1, x)[7] for x in xs])
    assert np.max(np.abs(fit - bucket_angle_trig(xs + P.geometry.EF_min))) < 1e-12


@pytest.mark.parametrize("i", range(4))
def test_map_derivatives_against_finite_differences(i):
    km = kinematic_model(P)
    idx = {0: (0, 1, 2), 1: (3, 4, 5), 2: (6, None, None), 3: (7, 8, 9)}[i]
    if idx[1] is None:
        return
    eps = 1e-5
    for s in np.linspace(0.0, HI[i], 9):
        x = np.full(4, 0.2)
        x[i] = s
        r = joint_maps(km, *x)
        xp, xm = x.copy(), x.copy()
        xp[i] += eps
        xm[i] -= eps
        rp, rm = joint_maps(km, *xp), joint_maps(km, *xm)
        assert r[idx[1]] == pytest.approx((rp[idx[0]] - rm[idx[0]]) / (2 * eps), rel=1e-6)
        assert r[idx[2]] == pytest.approx((rp[idx[1]] - rm[idx[1]]) / (2 * eps), rel=1e-5,
                                          abs=1e-6)


def test_lever_arms_within_figures_a17_a19():
    boom = [lever_arms((s, 0.3, 0.3, 0.3))[0] for s in np.linspace(0, HI[0], 40)]
    dipper = [lever_arms((0.3, s, 0.3, 0.3))[1] for s in np.linspace(0, HI[1], 40)]
    bucket = [lever_arms((0.3, 0.3, 0.3, s))[3] for s in np.linspace(0, HI[3], 40)]
    assert -0.5 <= min(boom) and max(boom) <= -0.1          # Figure A.17
    assert -0.4 <= min(dipper) and max(dipper) <= -0.15     # Figure A.18
    assert -0.5 <= min(bucket) and max(bucket) <= -0.1      # Figure A.19


def test_lever_arms_equal_thesis_trigonometry():
    """Virtual work dd/dq equals -sin(phi_B)|BO0| (eq. A.36) and -sin(phi_D)|DO1| (eq. A.37)."""
    g = P.geometry
    for s in np.linspace(0.0, HI[0], 7):
        d = g.AB_min + s
        phiB = math.acos((g.BO0 ** 2 + d ** 2 - g.AO0 ** 2) / (2 * g.BO0 * d))
        assert lever_arms((s, 0.2, 0, 0))[0] == pytest.approx(-math.sin(phiB) * g.BO0)
    for s in np.linspace(0.0, HI[1], 7):
        d = g.CD_min + s
        phiD = math.acos((g.DO1 ** 2 + d ** 2 - g.CO1 ** 2) / (2 * g.DO1 * d))
        assert lever_arms((0.2, s, 0, 0))[1] == pytest.approx(-math.sin(phiD) * g.DO1)


@settings(max_examples=30, deadline=None)
@given(strokes(), st.tuples(*(st.floats(-0.3, 0.3) for _ in range(4))))
def test_tool_jacobian_and_velocity(x, v):
    x = np.clip(np.array(x), 1e-4, HI - 1e-4)
    J = tool_jacobian(x)
    eps = 1e-6
    for j in range(4):
        e = np.zeros(4)
        e[j] = eps
        fd = (np.array(tool_point(x + e)[:2]) - np.array(tool_point(x - e)[:2])) / (2 * eps)
        assert J[:, j] == pytest.approx(fd, rel=1e-5, abs=1e-7)
    assert tool_point(x, v)[2:] == pytest.approx(J @ np.array(v), abs=1e-12)


def test_workspace_extent_consistent_with_figure_2_6():
    """Figure 2.6 spans x in [-4, 6] m and y in [-6, 6] m around the reachable region."""
    rng = np.random.default_rng(1)
    X = list(LO + (HI - LO) * rng.random((3000, 4)))
    X += [np.where(np.array(c), HI, LO) for c in itertools.product([0, 1], repeat=4)]
    pts = np.array([tool_point(x)[:2] for x in X])
    xmin, ymin = pts.min(axis=0)
    xmax, ymax = pts.max(axis=0)
    assert 5.5 < xmax < 6.5
    assert -6.5 < ymin < -5.5
    assert 4.5 < ymax < 6.0
    assert -4.0 < xmin < -2.0


# ------------------------------------------------------------------ range checks
@pytest.mark.parametrize("i,name", list(enumerate(["boom", "dipper", "extender", "bucket"])))
@pytest.mark.parametrize("where", ["low", "high", "nan"])
def test_out_of_range_strokes_name_cylinder_and_value(i, name, where):
    x = [0.2, 0.2, 0.2, 0.2]
    lo, hi = P.valid_range[i]
    x[i] = {"low": lo - 0.05, "high": hi + 0.05, "nan": float("nan")}[where]
    for fn in (stroke_to_joint, tool_point, gravity_cylinder_forces, mass_matrix_cylinder):
        with pytest.raises(InputRangeError, match=name) as err:
            fn(x)
        assert repr(x[i])[:5] in str(err.value)


def test_boom_valid_range_stops_short_of_singularity():
    assert P.geometry.boom_singular_stroke == pytest.approx(0.835)
    assert P.valid_range[0][1] < P.geometry.boom_singular_stroke
    with pytest.raises(ParameterError, match="singularity"):
        ArmParams(end_stops=EndStopParams(boom_upper=0.83))
    with pytest.raises(ParameterError):
        GeometryParams(AO0=-1.0)


def test_kernels_never_nan_slightly_outside():
    km = kinematic_model(P)
    for x in ([-0.05, -0.05, -0.05, -0.05], [0.9, 0.7, 1.2, 1.0]):
        assert all(math.isfinite(v) for v in joint_maps(km, *x))


# ------------------------------------------------------------------ dynamics
def test_mass_matrix_spd_over_grid_cylinder_and_joint_space():
    for x in grid(4):
        M = mass_matrix_cylinder(x)
        assert np.allclose(M, M.T, rtol=0, atol=1e-9 * np.abs(M).max())
        assert np.linalg.eigvalsh(M).min() > 50.0          # kg
        D, _, _, _ = joint_space_dynamics(x, np.zeros(4))
        assert np.allclose(D, D.T, atol=1e-9 * np.abs(D).max())
        assert np.linalg.eigvalsh(D).min() > 0.0
    # the extender entry is the translating mass m3 + m4 (prismatic joint)
    assert mass_matrix_cylinder((0.3, 0.3, 0.3, 0.3))[2, 2] == pytest.approx(149.0 + 213.0)


@settings(max_examples=25, deadline=None)
@given(strokes(), st.tuples(*(st.floats(-0.3, 0.3) for _ in range(4))))
@example(x=(0.0, 0.0, 0.0, 0.0), v=(0.0, 0.0, 0.0, 4e-07))  # a tiny velocity
def test_mdot_minus_2c_skew_and_c_v_equals_h(x, v):
    x = np.clip(np.array(x), 1e-3, HI - 1e-3)
    v = np.array(v)
    eps = 1e-6
    # Mdot is linear in v: difference along the unit direction (a fixed step eps, so the
    # round-off of the difference quotient does not grow as |v| shrinks) and scale by |v|
    speed = float(np.linalg.norm(v))
    u = v / speed if speed > 0.0 else v
    Mdot = speed * (mass_matrix_cylinder(x + eps * u)
                    - mass_matrix_cylinder(x - eps * u)) / (2 * eps)
    C = coriolis_matrix_cylinder(x, v)
    S = Mdot - 2 * C
    scale = max(1.0, np.abs(Mdot).max(), np.abs(C).max())
    assert np.abs(S + S.T).max() < 1e-5 * scale
    assert C @ v == pytest.approx(velocity_forces_cylinder(x, v), rel=1e-9, abs=1e-9)
    # joint space (eq. 2.27)
    D0, Cq, _, qd = joint_space_dynamics(x, v)
    Dp, _, _, _ = joint_space_dynamics(x + eps * u, v)
    Dm, _, _, _ = joint_space_dynamics(x - eps * u, v)
    Sq = speed * (Dp - Dm) / (2 * eps) - 2 * Cq
    assert np.abs(Sq + Sq.T).max() < 1e-5 * max(1.0, np.abs(Cq).max(), np.abs(D0).max())


def test_gravity_is_gradient_of_potential():
    dm = dynamic_model(P)
    eps = 1e-6
    for x in grid(3):
        x = np.clip(x, 1e-3, HI - 1e-3)
        G = gravity_cylinder_forces(x)
        for j in range(4):
            e = np.zeros(4)
            e[j] = eps
            fd = (potential_energy(dm, *(x + e)) - potential_energy(dm, *(x - e))) / (2 * eps)
            assert G[j] == pytest.approx(fd, rel=1e-6, abs=1e-3)


def test_kinetic_energy_against_dh_frames():
    """v^T M v / 2 equals sum m |v_cm|^2/2 + I w^2/2 with CM positions from the DH frames."""
    mp = P.mass
    x = np.array([0.35, 0.25, 0.4, 0.5])
    v = np.array([0.05, -0.08, 0.1, 0.12])

    def cms(xx):
        q = stroke_to_joint(xx)
        T = dh_transforms(q)
        cx = mp.cm4_x0 + mp.cm4_x1 * xx[3] + mp.cm4_x2 * xx[3] ** 2
        cy = mp.cm4_y0 + mp.cm4_y1 * xx[3] + mp.cm4_y2 * xx[3] ** 2
        local = [(T[0], (mp.cm1_x, mp.cm1_y, 0.0)), (T[1], (0.0, 0.0, mp.cm2_z)),
                 (T[2], (mp.cm3_x, mp.cm3_y, 0.0)), (T[3], (cx, cy, 0.0))]
        pts = [(Ti @ np.array([*c, 1.0]))[:2] for Ti, c in local]
        ang = [q[0], q[0] + q[1], q[0] + q[1], q[0] + q[1] + q[3]]
        return np.array(pts), np.array(ang)

    eps = 1e-6
    pp, ap = cms(x + eps * v)
    pm, am = cms(x - eps * v)
    vc = (pp - pm) / (2 * eps)
    w = (ap - am) / (2 * eps)
    masses = [mp.m1, mp.m2, mp.m3, mp.m4]
    inert = [mp.I1, mp.I2, mp.I3, mp.I4]
    T_ref = sum(0.5 * m * vi @ vi for m, vi in zip(masses, vc, strict=True))
    T_ref += sum(0.5 * i * wi ** 2 for i, wi in zip(inert, w, strict=True))
    M = mass_matrix_cylinder(x)
    assert 0.5 * v @ M @ v == pytest.approx(T_ref, rel=1e-7)
    # and the potential energy against the same DH positions
    pts, _ = cms(x)
    P_ref = mp.g * sum(m * p[1] for m, p in zip(masses, pts, strict=True))
    assert potential_energy(dynamic_model(P), *x) == pytest.approx(P_ref, rel=1e-12)


def _gravity_grid():
    b = np.linspace(0.05, 0.4, 8)          # xP1 axis of Figures 2.10/2.11
    d = np.linspace(0.0, HI[1], 12)        # xP2 axis
    return np.array([[gravity_cylinder_forces((xb, xd, 0.0, 0.0))[:2] for xd in d] for xb in b])


def test_boom_gravity_force_range_figure_2_10():
    G = _gravity_grid()[..., 0]
    assert -7.5e4 <= G.min() <= -6.5e4
    assert -4.5e4 <= G.max() <= -3.5e4
    # heaviest with the boom cylinder retracted and the dipper near horizontal (Section 2.1.2)
    i, j = np.unravel_index(G.argmin(), G.shape)
    assert i == 0
    q = stroke_to_joint((0.05, np.linspace(0.0, HI[1], 12)[j], 0, 0))
    assert abs(math.degrees(q[0] + q[1]) - 90.0) < 20.0


def test_dipper_gravity_force_lower_bound_figure_2_11():
    G = _gravity_grid()[..., 1]
    assert -4.5e4 <= G.min() <= -3.0e4
    assert G.max() > 0.0           # changes sign over the grid, as in Figure 2.11


@pytest.mark.xfail(reason="known deviation: with the Appendix A geometry and masses the dipper "
                   "leans 43 deg back past vertical at xP1 = 0.4, xP2 = 0.58 and needs "
                   "+2.8e4 N; Figure 2.11 tops out near +1e4 N. No printed parameter "
                   "reproduces the figure; at the scenario postures the dipper never leans "
                   "back, so Table 8.1 is unaffected (docs/model-notes.md)", strict=True)
def test_dipper_gravity_force_upper_bound_figure_2_11():
    assert _gravity_grid()[..., 1].max() <= 1.2e4


def test_stroke_jacobian_is_inverse_lever_arm():
    x = (0.2, 0.3, 0.4, 0.5)
    assert stroke_jacobian(x) * lever_arms(x) == pytest.approx(np.ones(4))


@settings(max_examples=30, deadline=None)
@given(strokes(), st.tuples(*(st.floats(-0.3, 0.3) for _ in range(4))))
def test_fast_terms_equal_reference_sums(x, v):
    dm = dynamic_model(P)
    fast = terms(dm, *x, *v)
    ref = terms_reference(dm, *x, *v)
    for a, b in zip(fast[:3], ref[:3], strict=True):
        assert np.asarray(a) == pytest.approx(np.asarray(b), rel=1e-12, abs=1e-9)
