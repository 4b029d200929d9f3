/*
 * Compiled per-step kernels of the valve-cylinder drive and the arm (optional).
 *
 * Each function here is a line-by-line transcription of a Python kernel, named beside it; the
 * Python code stays the definition of the physics and the fallback (components/native.py).
 * The transcription keeps the order of every floating-point operation and calls the same C
 * library functions (sqrt, pow, exp, tanh, acos, cos, sin) that Python's math module and
 * float power call, and it is compiled without contraction of multiply-adds
 * (-ffp-contract=off) and without fast-math, so that it gives the same results as the Python
 * kernels to the last bit; tests/test_native.py checks that on random and on simulated states.
 *
 * The kernels are plain C99 and libm; the end of the file binds them as the extension module
 * _bhkernels against CPython's stable ABI (3.10 and later), so one compiled file serves every
 * such Python. It is compiled by the FMU build (it travels inside each FMU) or on first use
 * (components/native.py).
 */
#define PY_SSIZE_T_CLEAN
#define Py_LIMITED_API 0x030a0000
#include <Python.h>
#include <math.h>
#include <stdlib.h>

#define BH_ABI 1

/* ======================================================================= drive */
/* parameter block of one drive (components/native.py: drive_block) */
enum {
    D_KA, D_KB, D_PTR, D_DB, D_AA, D_AB, D_CL, D_G, D_PREL, D_PAC, D_PMIN, D_PMAX,
    D_VA0, D_VB0, D_VMIN, D_BA, D_BINVBF, D_BINVC, D_BC, D_BP0, D_BPMIN, D_THREE, D_IX,
    D_AC, /* continuous spool matrix A, 3x3 row major (2x2 in the first 4 for two states) */
    D_BCV = D_AC + 9, /* continuous spool input vector B (3) */
    D_N = D_BCV + 3
};

/* fluid.BulkModulus.__call__ */
static double bulk_modulus(const double *P, double p)
{
    double pa = p + P[D_BP0];
    if (pa < P[D_BPMIN])
        pa = P[D_BPMIN];
    double eps = 1.0 / (P[D_BA] * pow(pa / P[D_BP0], P[D_BINVC]) + 1.0);
    return 1.0 / (P[D_BINVBF] + eps / (P[D_BC] * pa));
}

/* valve.signed_sqrt */
static double signed_sqrt(double dp, double p_tr)
{
    if (dp >= p_tr)
        return sqrt(dp);
    if (dp <= -p_tr)
        return -sqrt(-dp);
    double r = dp / p_tr;
    return dp * (5.0 - r * r) / (4.0 * sqrt(p_tr));
}

/* valve.signed_sqrt_slope */
static double signed_sqrt_slope(double dp, double p_tr)
{
    double adp = fabs(dp);
    if (adp >= p_tr)
        return 0.5 / sqrt(adp);
    double r = dp / p_tr;
    return (5.0 - 3.0 * r * r) / (4.0 * sqrt(p_tr));
}

/* valve.opening */
static double opening(double x_v, double dead_band)
{
    if (x_v > 100.0)
        x_v = 100.0;
    else if (x_v < -100.0)
        x_v = -100.0;
    if (dead_band <= 0.0)
        return x_v;
    if (x_v > dead_band)
        return x_v - dead_band;
    if (x_v < -dead_band)
        return x_v + dead_band;
    return 0.0;
}

/*
 * drive.ValveCylinder._step: n sub-steps of length hs.
 *   ad (9), bd (3): the zero-order-hold spool matrices for hs (row major; 2x2 in ad[0..3])
 *   s: spool[0..2], p_a, p_b (in/out; written only when the result is finite)
 *   uk: the command of every sub-step (n)
 *   out: vol_s, vol_t, vol_c, impulse, then the new spool (3), p_a, p_b (also when not finite)
 * Returns 0, or 1 when the new state is not finite (s unchanged).
 */
static int bh_drive_step(const double *P, const double *ad, const double *bd, double *st,
                  const double *uk, int n, double hs, double p_s, double x, double v,
                  double *out)
{
    const int ix = (int)P[D_IX];
    const int three = P[D_THREE] != 0.0;
    const double ka = P[D_KA], kb = P[D_KB], ptr = P[D_PTR], db = P[D_DB];
    const double aa = P[D_AA], ab = P[D_AB], cl = P[D_CL], g = P[D_G];
    const double prel = P[D_PREL], pac = P[D_PAC], pmin = P[D_PMIN], pmax = P[D_PMAX];
    const double va0 = P[D_VA0], vb0 = P[D_VB0], vmin = P[D_VMIN];
    double s[3] = {st[0], st[1], three ? st[2] : 0.0};
    double p_a = st[3], p_b = st[4];
    double vol_s = 0.0, vol_t = 0.0, vol_c = 0.0, impulse = 0.0;
    double f_old = p_a * aa - p_b * ab;
    for (int k = 0; k < n; k++) {
        double u = uk[k];
        double xv_old = s[ix];
        if (three) {
            double s0 = s[0], s1 = s[1], s2 = s[2];
            s[0] = ad[0] * s0 + ad[1] * s1 + ad[2] * s2 + bd[0] * u;
            s[1] = ad[3] * s0 + ad[4] * s1 + ad[5] * s2 + bd[1] * u;
            s[2] = ad[6] * s0 + ad[7] * s1 + ad[8] * s2 + bd[2] * u;
        } else {
            double s0 = s[0], s1 = s[1];
            s[0] = ad[0] * s0 + ad[1] * s1 + bd[0] * u;
            s[1] = ad[2] * s0 + ad[3] * s1 + bd[1] * u;
        }
        double o = opening(0.5 * (xv_old + s[ix]), db);
        double xm = x + v * ((double)k + 0.5) * hs;
        double va = va0 + aa * xm;
        double vb = vb0 - ab * xm;
        if (va < vmin)
            va = vmin;
        if (vb < vmin)
            vb = vmin;
        double qa, da, qb, dbs;
        if (o >= 0.0) {
            qa = ka * o * signed_sqrt(p_s - p_a, ptr);
            da = -ka * o * signed_sqrt_slope(p_s - p_a, ptr);
            qb = -kb * o * signed_sqrt(p_b, ptr);
            dbs = -kb * o * signed_sqrt_slope(p_b, ptr);
        } else {
            qa = ka * o * signed_sqrt(p_a, ptr);
            da = ka * o * signed_sqrt_slope(p_a, ptr);
            qb = -kb * o * signed_sqrt(p_s - p_b, ptr);
            dbs = kb * o * signed_sqrt_slope(p_s - p_b, ptr);
        }
        double ra = 0.0, rb = 0.0, ga = 0.0, gb = 0.0;
        if (p_a > prel) {
            ra = -g * (p_a - prel);
            ga = -g;
        } else if (p_a < pac) {
            ra = g * (pac - p_a);
            ga = -g;
        }
        if (p_b > prel) {
            rb = -g * (p_b - prel);
            gb = -g;
        } else if (p_b < pac) {
            rb = g * (pac - p_b);
            gb = -g;
        }
        double leak = cl * (p_b - p_a);
        double ca = hs * bulk_modulus(P, p_a) / va;
        double cb = hs * bulk_modulus(P, p_b) / vb;
        double dpa = ca * (qa + ra + leak - aa * v) / (1.0 - ca * (da + ga));
        double dpb = cb * (qb + rb - leak + ab * v) / (1.0 - cb * (dbs + gb));
        qa += da * dpa;
        qb += dbs * dpb;
        ra += ga * dpa;
        rb += gb * dpb;
        double pa_new = p_a + dpa;
        double pb_new = p_b + dpb;
        if (pa_new > pmax || pa_new < pmin) {
            double lim = pa_new > pmax ? pmax : pmin;
            ra += (lim - pa_new) / ca;
            pa_new = lim;
        }
        if (pb_new > pmax || pb_new < pmin) {
            double lim = pb_new > pmax ? pmax : pmin;
            rb += (lim - pb_new) / cb;
            pb_new = lim;
        }
        vol_c += hs * ((pa_new - p_a) / ca + (pb_new - p_b) / cb);
        if (o >= 0.0) {
            vol_s += hs * qa;
            vol_t -= hs * qb;
        } else {
            vol_s += hs * qb;
            vol_t -= hs * qa;
        }
        vol_t -= hs * (ra + rb);
        double f_new = pa_new * aa - pb_new * ab;
        impulse += 0.5 * hs * (f_old + f_new);
        f_old = f_new;
        p_a = pa_new;
        p_b = pb_new;
    }
    out[0] = vol_s;
    out[1] = vol_t;
    out[2] = vol_c;
    out[3] = impulse;
    out[4] = s[0];
    out[5] = s[1];
    out[6] = s[2];
    out[7] = p_a;
    out[8] = p_b;
    if (!(isfinite(p_a) && isfinite(p_b) && isfinite(s[0]) && isfinite(s[1])
          && isfinite(s[2])))
        return 1;
    st[0] = s[0];
    st[1] = s[1];
    if (three)
        st[2] = s[2];
    st[3] = p_a;
    st[4] = p_b;
    return 0;
}

/*
 * drive.ValveCylinder.derivatives_and_outputs: y = spool (2 or 3), p_a, p_b;
 * dy the same length; out: force, supply flow.
 */
static void bh_drive_derivatives(const double *P, const double *y, double u, double p_s, double x,
                          double v, double *dy, double *out)
{
    const int three = P[D_THREE] != 0.0;
    const int ns = three ? 3 : 2;
    const double *ar = P + D_AC, *bv = P + D_BCV;
    if (three) {
        double s0 = y[0], s1 = y[1], s2 = y[2];
        for (int i = 0; i < 3; i++)
            dy[i] = ar[3 * i] * s0 + ar[3 * i + 1] * s1 + ar[3 * i + 2] * s2 + bv[i] * u;
    } else {
        double s0 = y[0], s1 = y[1];
        for (int i = 0; i < 2; i++)
            dy[i] = ar[3 * i] * s0 + ar[3 * i + 1] * s1 + bv[i] * u;
    }
    const double p_a = y[ns], p_b = y[ns + 1];
    const double ptr = P[D_PTR], g = P[D_G], prel = P[D_PREL], pac = P[D_PAC];
    const double aa = P[D_AA], ab = P[D_AB];
    double o = opening(y[(int)P[D_IX]], P[D_DB]);
    double qa, qb;
    if (o >= 0.0) {
        qa = P[D_KA] * o * signed_sqrt(p_s - p_a, ptr);
        qb = -P[D_KB] * o * signed_sqrt(p_b, ptr);
    } else {
        qa = P[D_KA] * o * signed_sqrt(p_a, ptr);
        qb = -P[D_KB] * o * signed_sqrt(p_s - p_b, ptr);
    }
    double ra = p_a > prel ? -g * (p_a - prel) : (p_a < pac ? g * (pac - p_a) : 0.0);
    double rb = p_b > prel ? -g * (p_b - prel) : (p_b < pac ? g * (pac - p_b) : 0.0);
    double va = P[D_VA0] + aa * x, vb = P[D_VB0] - ab * x;
    if (P[D_VMIN] > va)
        va = P[D_VMIN];
    if (P[D_VMIN] > vb)
        vb = P[D_VMIN];
    double leak = P[D_CL] * (p_b - p_a);
    dy[ns] = bulk_modulus(P, p_a) / va * (qa + ra + leak - aa * v);
    dy[ns + 1] = bulk_modulus(P, p_b) / vb * (qb + rb - leak + ab * v);
    out[0] = p_a * aa - p_b * ab;
    out[1] = o >= 0.0 ? qa : qb;
}

/* ======================================================================= power unit */
/* parameter block (power_unit.PowerUnit._block) */
enum {
    U_KP, U_KI, U_PCMD, U_CL, U_G, U_PREL, U_PMAX, U_QMAX, U_VC,
    U_BA, U_BINVBF, U_BINVC, U_BC, U_BP0, U_BPMIN, U_N
};

/* the oil's constants of a power-unit block, in the drive layout bulk_modulus reads */
static void pump_beta(const double *P, double *beta)
{
    beta[D_BA] = P[U_BA];
    beta[D_BINVBF] = P[U_BINVBF];
    beta[D_BINVC] = P[U_BINVC];
    beta[D_BC] = P[U_BC];
    beta[D_BP0] = P[U_BP0];
    beta[D_BPMIN] = P[U_BPMIN];
}

/*
 * power_unit.PowerUnit._step: n sub-steps of length hs with the swash-plate ZOH d (a00, a01,
 * a10, a11, b0, b1). st: p_s, alpha, alpha_dot, z (in/out, written only when finite).
 * out: p_s, alpha, alpha_dot, z, vol_pump. Returns 1 when not finite.
 */
static int bh_pump_step(const double *P, const double *d, double *st, double q_load, int n,
                        double hs, double *out)
{
    const double a00 = d[0], a01 = d[1], a10 = d[2], a11 = d[3], b0 = d[4], b1 = d[5];
    const double kp = P[U_KP], ki = P[U_KI], pcmd = P[U_PCMD], cl = P[U_CL], g = P[U_G];
    const double prel = P[U_PREL], pmax = P[U_PMAX], qmax = P[U_QMAX], vc = P[U_VC];
    double beta[D_N];
    pump_beta(P, beta);
    double ps = st[0], al = st[1], ad_ = st[2], z = st[3];
    double vol_pump = 0.0;
    for (int k = 0; k < n; k++) {
        double e = pcmd - ps;
        double u = kp * e + z;
        int windup = (u >= 1.0 && e > 0.0) || (u <= 0.0 && e < 0.0);
        u = u < 0.0 ? 0.0 : (u > 1.0 ? 1.0 : u);
        double al_old = al;
        double al_new = a00 * al + a01 * ad_ + b0 * u;
        double ad_new = a10 * al + a11 * ad_ + b1 * u;
        al = al_new;
        ad_ = ad_new;
        double am = 0.5 * (al_old + al);
        am = am < 0.0 ? 0.0 : (am > 1.0 ? 1.0 : am);
        double q_p = qmax * am;
        double rel = 0.0, grel = 0.0;
        if (ps > prel) {
            rel = -g * (ps - prel);
            grel = -g;
        }
        double c = hs * bulk_modulus(beta, ps) / vc;
        double dps = c * (q_p - q_load - cl * ps + rel) / (1.0 + c * (cl - grel));
        ps += dps;
        if (ps < 0.0)
            ps = 0.0;
        else if (ps > pmax)
            ps = pmax;
        if (!windup) {
            z += ki * e * hs;
            z = z < 0.0 ? 0.0 : (z > 1.0 ? 1.0 : z);
        }
        vol_pump += q_p * hs;
    }
    out[0] = ps;
    out[1] = al;
    out[2] = ad_;
    out[3] = z;
    out[4] = vol_pump;
    if (!(isfinite(ps) && isfinite(al) && isfinite(ad_) && isfinite(z) && isfinite(vol_pump)))
        return 1;
    st[0] = ps;
    st[1] = al;
    st[2] = ad_;
    st[3] = z;
    return 0;
}

/* ======================================================================= arm */
/* constants of the arm (components/native.py: arm_block) */
enum {
    /* kinematics.KinematicModel */
    K_K1, K_C1, K_PSI1, K_K2, K_C2, K_PSI2, K_DMIN0, K_DMIN1, K_DMIN2, K_DMIN3, K_A1, K_A4,
    K_H2K, K_H2C, K_H3OFF, K_FOK, K_FOC, K_P31K, K_P31C, K_P32K, K_P32C, K_TH4OFF,
    /* dynamics.DynamicModel */
    M_M1, M_M2, M_M3, M_M4, M_U1, M_W1, M_CM2, M_CM3X, M_CM3Y, M_CX0, M_CX1, M_CX2,
    M_CY0, M_CY1, M_CY2, M_I1, M_I23, M_I4, M_G,
    /* friction.friction_constants x 4, then (lo, hi, k, c, ramp) of the stops x 4 */
    A_FRIC, A_STOPS = A_FRIC + 20,
    A_VALID = A_STOPS + 20, /* (lo, hi) x 4 */
    A_GAMMA = A_VALID + 8,
    A_N
};

/* kinematics._acos_map */
static void acos_map(double k, double c, double psi, double d, double *r)
{
    double u = (k - d * d) / c;
    if (u > 0.999999)
        u = 0.999999;
    else if (u < -0.999999)
        u = -0.999999;
    double s = sqrt(1.0 - u * u);
    r[0] = psi - acos(u);
    r[1] = -2.0 * d / (c * s);
    r[2] = -2.0 / (c * s) + 4.0 * d * d * u / (c * c * s * s * s);
}

/* kinematics._acos_jet */
static void acos_jet(double u0, double u1, double u2, double *r)
{
    if (u0 > 0.999999)
        u0 = 0.999999;
    else if (u0 < -0.999999)
        u0 = -0.999999;
    double s = sqrt(1.0 - u0 * u0);
    r[0] = acos(u0);
    r[1] = -u1 / s;
    r[2] = -u2 / s - u0 * u1 * u1 / (s * s * s);
}

/* kinematics._div_jet */
static void div_jet(double a0, double a1, double a2, double b0, double b1, double b2,
                    double *r)
{
    double f = a0 / b0;
    double f1 = (a1 - f * b1) / b0;
    r[0] = f;
    r[1] = f1;
    r[2] = (a2 - 2.0 * f1 * b1 - f * b2) / b0;
}

/* kinematics._bucket_jet */
static void bucket_jet(const double *A, double d, double *r)
{
    double h2[3], j[3], p31[3], p32[3];
    acos_jet(A[K_H2K] - A[K_H2C] * d * d, -2.0 * A[K_H2C] * d, -2.0 * A[K_H2C], h2);
    double c = cos(A[K_H3OFF] + h2[0]), sn = sin(A[K_H3OFF] + h2[0]);
    double q0 = A[K_FOK] - A[K_FOC] * c;
    double q1 = A[K_FOC] * sn * h2[1];
    double q2 = A[K_FOC] * (c * h2[1] * h2[1] + sn * h2[2]);
    double r0 = sqrt(q0);
    double r1 = q1 / (2.0 * r0);
    double r2 = q2 / (2.0 * r0) - q1 * q1 / (4.0 * q0 * r0);
    div_jet(A[K_P31K] + q0, q1, q2, A[K_P31C] * r0, A[K_P31C] * r1, A[K_P31C] * r2, j);
    acos_jet(j[0], j[1], j[2], p31);
    div_jet(A[K_P32K] + q0, q1, q2, A[K_P32C] * r0, A[K_P32C] * r1, A[K_P32C] * r2, j);
    acos_jet(j[0], j[1], j[2], p32);
    r[0] = A[K_TH4OFF] - p31[0] - p32[0];
    r[1] = -p31[1] - p32[1];
    r[2] = -p31[2] - p32[2];
}

/* kinematics.joint_maps: th1, th1', th1'', th2, th2', th2'', d3, th4, th4', th4'' */
static void joint_maps(const double *A, const double *x, double *r)
{
    acos_map(A[K_K1], A[K_C1], A[K_PSI1], A[K_DMIN0] + x[0], r);
    acos_map(A[K_K2], A[K_C2], A[K_PSI2], A[K_DMIN1] + x[1], r + 3);
    r[6] = A[K_DMIN2] + x[2];
    bucket_jet(A, A[K_DMIN3] + x[3], r + 7);
}

/* kinematics.tool_kernel from the joint maps jm */
static void tool_from_maps(const double *A, const double *jm, const double *v, double *out)
{
    double th1 = jm[0], t1 = jm[1], th2 = jm[3], t2 = jm[4], d3 = jm[6], th4 = jm[7];
    double t4 = jm[8];
    double p2 = th1 + th2;
    double p4 = p2 + th4;
    double c1 = cos(th1), s1 = sin(th1), c2 = cos(p2), s2 = sin(p2), c4 = cos(p4);
    double s4 = sin(p4);
    double a1 = A[K_A1], a4 = A[K_A4];
    double w1 = t1 * v[0];
    double w2 = w1 + t2 * v[1];
    double w4 = w2 + t4 * v[3];
    out[0] = a1 * c1 + d3 * s2 + a4 * c4;
    out[1] = a1 * s1 - d3 * c2 + a4 * s4;
    out[2] = -a1 * s1 * w1 + v[2] * s2 + d3 * c2 * w2 - a4 * s4 * w4;
    out[3] = a1 * c1 * w1 - v[2] * c2 + d3 * s2 * w2 + a4 * c4 * w4;
}

/* dynamics.terms (with dynamics._points inlined): M (4x4 row major), h, G, jt (4 x (x, y)) */
typedef struct {
    double M[4][4], h[4], G[4], jt[4][2];
} Terms;

static void terms(const double *A, const double *x, const double *v, Terms *T)
{
    double jm[10];
    joint_maps(A, x, jm);
    double th1 = jm[0], t1 = jm[1], t1d = jm[2], th2 = jm[3], t2 = jm[4], t2d = jm[5];
    double d3 = jm[6], th4 = jm[7], t4 = jm[8], t4d = jm[9];
    double v0 = v[0], v1 = v[1], v2 = v[2], v3 = v[3], x3 = x[3];
    double p2 = th1 + th2;
    double p4 = p2 + th4;
    double c1 = cos(th1), s1 = sin(th1);
    double c2 = cos(p2), s2 = sin(p2);
    double c4 = cos(p4), s4 = sin(p4);
    double w1 = t1 * v0;
    double w2 = w1 + t2 * v1;
    double w4 = w2 + t4 * v3;
    double ab1 = t1d * v0 * v0;
    double ab2 = ab1 + t2d * v1 * v1;
    double ab4 = ab2 + t4d * v3 * v3;
    double w1s = w1 * w1, w2s = w2 * w2, w4s = w4 * w4;
    double a1 = A[K_A1];
    double a4 = A[K_A4];
    double u, w, ae, an, P1x, P1y, P2x, P2y, P4x, P4y;

    double o1x = -a1 * s1, o1y = a1 * c1;
    double o1ax = -a1 * w1s * c1 + a1 * ab1 * (-s1);
    double o1ay = -a1 * w1s * s1 + a1 * ab1 * c1;

    /* body 1 */
    u = A[M_U1];
    w = A[M_W1];
    P1x = -u * s1 - w * c1;
    P1y = u * c1 - w * s1;
    ae = -u * w1s - w * ab1;
    an = u * ab1 - w * w1s;
    double a0x = P1x * t1, a0y = P1y * t1;
    double e1x = ae * c1 - an * s1, e1y = ae * s1 + an * c1;

    /* body 2 */
    double k = A[M_CM2];
    P2x = k * c2;
    P2y = k * s2;
    ae = k * ab2;
    an = k * w2s;
    double b0x = (o1x + P2x) * t1, b0y = (o1y + P2y) * t1;
    double b1x = P2x * t2, b1y = P2y * t2;
    double e2x = o1ax + ae * c2 - an * s2, e2y = o1ay + ae * s2 + an * c2;

    /* body 3 */
    u = A[M_CM3X];
    w = A[M_CM3Y] - d3;
    P2x = -u * s2 - w * c2;
    P2y = u * c2 - w * s2;
    ae = -u * w2s + 2.0 * v2 * w2 - w * ab2;
    an = u * ab2 - w * w2s;
    double c0x = (o1x + P2x) * t1, c0y = (o1y + P2y) * t1;
    double c1x = P2x * t2, c1y = P2y * t2;
    double c2x = s2, c2y = -c2;
    double e3x = o1ax + ae * c2 - an * s2, e3y = o1ay + ae * s2 + an * c2;

    /* O3 */
    double q2x = d3 * c2, q2y = d3 * s2;
    ae = 2.0 * v2 * w2 + d3 * ab2;
    an = d3 * w2s;
    double o3ax = o1ax + ae * c2 - an * s2;
    double o3ay = o1ay + ae * s2 + an * c2;

    /* body 4 */
    double cx = A[M_CX0] + (A[M_CX1] + A[M_CX2] * x3) * x3;
    double cy = A[M_CY0] + (A[M_CY1] + A[M_CY2] * x3) * x3;
    double cxp = A[M_CX1] + 2.0 * A[M_CX2] * x3, cyp = A[M_CY1] + 2.0 * A[M_CY2] * x3;
    double cxpp = 2.0 * A[M_CX2], cypp = 2.0 * A[M_CY2];
    u = a4 + cx;
    w = cy;
    P4x = -u * s4 - w * c4;
    P4y = u * c4 - w * s4;
    double L4x = cxp * c4 - cyp * s4, L4y = cxp * s4 + cyp * c4;
    double vv = v3 * v3;
    ae = cxpp * vv - u * w4s - 2.0 * cyp * v3 * w4 - w * ab4;
    an = cypp * vv + 2.0 * cxp * v3 * w4 + u * ab4 - w * w4s;
    double d0x = (o1x + q2x + P4x) * t1, d0y = (o1y + q2y + P4y) * t1;
    double d1x = (q2x + P4x) * t2, d1y = (q2y + P4y) * t2;
    double d2x = s2, d2y = -c2;
    double d3x = P4x * t4 + L4x, d3y = P4y * t4 + L4y;
    double e4x = o3ax + ae * c4 - an * s4, e4y = o3ay + ae * s4 + an * c4;

    /* tool point O4 */
    P4x = -a4 * s4;
    P4y = a4 * c4;
    T->jt[0][0] = (o1x + q2x + P4x) * t1;
    T->jt[0][1] = (o1y + q2y + P4y) * t1;
    T->jt[1][0] = (q2x + P4x) * t2;
    T->jt[1][1] = (q2y + P4y) * t2;
    T->jt[2][0] = s2;
    T->jt[2][1] = -c2;
    T->jt[3][0] = P4x * t4;
    T->jt[3][1] = P4y * t4;

    double m1 = A[M_M1], m2 = A[M_M2], m3 = A[M_M3], m4 = A[M_M4];
    double I1 = A[M_I1], I23 = A[M_I23], I4 = A[M_I4];
    double I234 = I23 + I4;
    double g = A[M_G];
    double M00 = (m1 * (a0x * a0x + a0y * a0y) + m2 * (b0x * b0x + b0y * b0y)
                  + m3 * (c0x * c0x + c0y * c0y) + m4 * (d0x * d0x + d0y * d0y)
                  + (I1 + I234) * t1 * t1);
    double M01 = (m2 * (b0x * b1x + b0y * b1y) + m3 * (c0x * c1x + c0y * c1y)
                  + m4 * (d0x * d1x + d0y * d1y) + I234 * t1 * t2);
    double M02 = m3 * (c0x * c2x + c0y * c2y) + m4 * (d0x * d2x + d0y * d2y);
    double M03 = m4 * (d0x * d3x + d0y * d3y) + I4 * t1 * t4;
    double M11 = (m2 * (b1x * b1x + b1y * b1y) + m3 * (c1x * c1x + c1y * c1y)
                  + m4 * (d1x * d1x + d1y * d1y) + I234 * t2 * t2);
    double M12 = m3 * (c1x * c2x + c1y * c2y) + m4 * (d1x * d2x + d1y * d2y);
    double M13 = m4 * (d1x * d3x + d1y * d3y) + I4 * t2 * t4;
    double M22 = m3 * (c2x * c2x + c2y * c2y) + m4 * (d2x * d2x + d2y * d2y);
    double M23 = m4 * (d2x * d3x + d2y * d3y);
    double M33 = m4 * (d3x * d3x + d3y * d3y) + I4 * t4 * t4;
    double i4a = I4 * ab4;
    double i234a = I23 * ab2 + i4a;
    T->h[0] = (m1 * (a0x * e1x + a0y * e1y) + m2 * (b0x * e2x + b0y * e2y)
               + m3 * (c0x * e3x + c0y * e3y) + m4 * (d0x * e4x + d0y * e4y)
               + t1 * (I1 * ab1 + i234a));
    T->h[1] = (m2 * (b1x * e2x + b1y * e2y) + m3 * (c1x * e3x + c1y * e3y)
               + m4 * (d1x * e4x + d1y * e4y) + t2 * i234a);
    T->h[2] = m3 * (c2x * e3x + c2y * e3y) + m4 * (d2x * e4x + d2y * e4y);
    T->h[3] = m4 * (d3x * e4x + d3y * e4y) + t4 * i4a;
    T->G[0] = g * (m1 * a0y + m2 * b0y + m3 * c0y + m4 * d0y);
    T->G[1] = g * (m2 * b1y + m3 * c1y + m4 * d1y);
    T->G[2] = g * (m3 * c2y + m4 * d2y);
    T->G[3] = g * m4 * d3y;
    T->M[0][0] = M00; T->M[0][1] = M01; T->M[0][2] = M02; T->M[0][3] = M03;
    T->M[1][0] = M01; T->M[1][1] = M11; T->M[1][2] = M12; T->M[1][3] = M13;
    T->M[2][0] = M02; T->M[2][1] = M12; T->M[2][2] = M22; T->M[2][3] = M23;
    T->M[3][0] = M03; T->M[3][1] = M13; T->M[3][2] = M23; T->M[3][3] = M33;
}

/* friction.friction_kernel: force and clipped slope */
static void friction(const double *fc, double v, double *ff, double *slope)
{
    double B = fc[0], Fc = fc[1], Fs = fc[2], ic1 = fc[3], ic2 = fc[4];
    double z = v * ic2, th, sech2;
    if (z > 20.0) {
        th = 1.0;
        sech2 = 0.0;
    } else if (z < -20.0) {
        th = -1.0;
        sech2 = 0.0;
    } else {
        th = tanh(z);
        sech2 = 1.0 - th * th;
    }
    double ex = Fs * exp(-fabs(v) * ic1);
    double level = Fc + ex;
    double sl = B + level * sech2 * ic2 - fabs(th) * ex * ic1;
    *ff = B * v + th * level;
    *slope = sl > 0.0 ? sl : 0.0;
}

/* endstops.end_stop_kernel: force, engaged k, engaged c */
static void end_stop(double x, double v, double lo, double hi, double k, double c,
                     double ramp, double *f_out, double *ke, double *ce_out)
{
    if (x < lo) {
        double p = lo - x;
        double ce = p >= ramp ? c : c * p / ramp;
        double f = k * p - ce * v;
        *ke = k;
        if (f > 0.0) {
            *f_out = f;
            *ce_out = ce;
        } else {
            *f_out = 0.0;
            *ce_out = 0.0;
        }
        return;
    }
    if (x > hi) {
        double p = x - hi;
        double ce = p >= ramp ? c : c * p / ramp;
        double f = k * p + ce * v;
        *ke = k;
        if (f > 0.0) {
            *f_out = -f;
            *ce_out = ce;
        } else {
            *f_out = 0.0;
            *ce_out = 0.0;
        }
        return;
    }
    *f_out = 0.0;
    *ke = 0.0;
    *ce_out = 0.0;
}

/* integration._forces: net force r and the stiff diagonal parts bd, kd (T holds M) */
static void forces(const double *A, const double *x, const double *v, const double *f,
                   const double *ft, const int *on, const Terms *T, double *r, double *bd,
                   double *kd)
{
    double fx = ft[0], fy = ft[1];
    for (int i = 0; i < 4; i++) {
        double xi = x[i], vi = v[i], ff, slope, fes, ke, ce;
        friction(A + A_FRIC + 5 * i, vi, &ff, &slope);
        const double *st = A + A_STOPS + 5 * i;
        double lo = st[0], hi = st[1], k = st[2], c = st[3], ramp = st[4];
        if (on[i] || !(lo <= xi && xi <= hi))
            c *= sqrt(T->M[i][i]);
        end_stop(xi, vi, lo, hi, k, c, ramp, &fes, &ke, &ce);
        if (on[i]) {
            ke = k;
            ce = c;
        }
        r[i] = f[i] + T->jt[i][0] * fx + T->jt[i][1] * fy - T->h[i] - T->G[i] - ff + fes;
        bd[i] = slope + ce;
        kd[i] = ke;
    }
}

/* integration._chol: lower factor of a 4x4 SPD matrix */
static void chol(const double (*A)[4], double *L)
{
    double a00 = sqrt(A[0][0]);
    double l10 = A[1][0] / a00;
    double l20 = A[2][0] / a00;
    double l30 = A[3][0] / a00;
    double a11 = sqrt(A[1][1] - l10 * l10);
    double l21 = (A[2][1] - l20 * l10) / a11;
    double l31 = (A[3][1] - l30 * l10) / a11;
    double a22 = sqrt(A[2][2] - l20 * l20 - l21 * l21);
    double l32 = (A[3][2] - l30 * l20 - l31 * l21) / a22;
    double a33 = sqrt(A[3][3] - l30 * l30 - l31 * l31 - l32 * l32);
    L[0] = a00; L[1] = l10; L[2] = l20; L[3] = l30; L[4] = a11;
    L[5] = l21; L[6] = l31; L[7] = a22; L[8] = l32; L[9] = a33;
}

/* integration._chol_solve */
static void chol_solve(const double *L, const double *b, double *z)
{
    double a00 = L[0], l10 = L[1], l20 = L[2], l30 = L[3], a11 = L[4];
    double l21 = L[5], l31 = L[6], a22 = L[7], l32 = L[8], a33 = L[9];
    double y0 = b[0] / a00;
    double y1 = (b[1] - l10 * y0) / a11;
    double y2 = (b[2] - l20 * y0 - l21 * y1) / a22;
    double y3 = (b[3] - l30 * y0 - l31 * y1 - l32 * y2) / a33;
    z[3] = y3 / a33;
    z[2] = (y2 - l32 * z[3]) / a22;
    z[1] = (y1 - l21 * z[2] - l31 * z[3]) / a11;
    z[0] = (y0 - l10 * z[1] - l20 * z[2] - l30 * z[3]) / a00;
}

static const int OFF[4] = {0, 0, 0, 0};

/* integration.accel_kernel */
static void bh_arm_accel(const double *A, const double *x, const double *v, const double *f,
                  const double *ft, double *acc)
{
    Terms T;
    double r[4], bd[4], kd[4], L[10];
    terms(A, x, v, &T);
    forces(A, x, v, f, ft, OFF, &T, r, bd, kd);
    chol((const double (*)[4])T.M, L);
    chol_solve(L, r, acc);
}

static void engaged(const double *A, const double *x, int *on)
{
    for (int i = 0; i < 4; i++) {
        const double *st = A + A_STOPS + 5 * i;
        on[i] = !(st[0] <= x[i] && x[i] <= st[1]);
    }
}

/* integration._ros2_pass */
static void ros2_pass(const double *A, const double *x, const double *v, const double *f,
                      const double *ft, double h, const int *on, const Terms *T, double *xn,
                      double *vn, double *x2)
{
    double gh = A[A_GAMMA] * h;
    double r[4], bd[4], kd[4], W[4][4], L[10], L2[10], b[4], kv1[4], kx1[4], v2[4];
    double r2[4], bd2[4], kd2[4], a2[4], d[4], rx2[4], kv2[4];
    Terms T2;
    forces(A, x, v, f, ft, on, T, r, bd, kd);
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++)
            W[i][j] = T->M[i][j];
    for (int i = 0; i < 4; i++)
        W[i][i] += gh * bd[i] + gh * gh * kd[i];
    chol((const double (*)[4])W, L);
    for (int i = 0; i < 4; i++)
        b[i] = r[i] - gh * kd[i] * v[i];
    chol_solve(L, b, kv1);
    for (int i = 0; i < 4; i++)
        kx1[i] = v[i] + gh * kv1[i];
    for (int i = 0; i < 4; i++)
        x2[i] = x[i] + h * kx1[i];
    for (int i = 0; i < 4; i++)
        v2[i] = v[i] + h * kv1[i];
    terms(A, x2, v2, &T2);
    forces(A, x2, v2, f, ft, OFF, &T2, r2, bd2, kd2);
    chol((const double (*)[4])T2.M, L2);
    chol_solve(L2, r2, a2);
    for (int i = 0; i < 4; i++)
        d[i] = a2[i] - 2.0 * kv1[i];
    for (int i = 0; i < 4; i++)
        rx2[i] = v2[i] - 2.0 * kx1[i];
    const double (*M)[4] = T->M;
    for (int i = 0; i < 4; i++)
        b[i] = M[i][0] * d[0] + M[i][1] * d[1] + M[i][2] * d[2] + M[i][3] * d[3]
               - gh * kd[i] * rx2[i];
    chol_solve(L, b, kv2);
    for (int i = 0; i < 4; i++)
        xn[i] = x[i] + h * (1.5 * kx1[i] + 0.5 * (rx2[i] + gh * kv2[i]));
    for (int i = 0; i < 4; i++)
        vn[i] = v[i] + h * (1.5 * kv1[i] + 0.5 * kv2[i]);
}

/* integration.ros2_step: x, v in, xn, vn out */
static void ros2_step(const double *A, const double *x, const double *v, const double *f,
                      const double *ft, double h, double *xn, double *vn)
{
    int on[4], e2[4], en[4];
    double x2[4];
    Terms T;
    engaged(A, x, on);
    terms(A, x, v, &T);
    for (int it = 0; it < 2; it++) {
        ros2_pass(A, x, v, f, ft, h, on, &T, xn, vn, x2);
        engaged(A, x2, e2);
        engaged(A, xn, en);
        int same = 1;
        for (int i = 0; i < 4; i++) {
            int need = on[i] || e2[i] || en[i];
            if (need != on[i])
                same = 0;
            on[i] = need;
        }
        if (same)
            break;
    }
}

/* arm outputs after a step: x (4), v (4), theta1, theta2, d3, theta4, tool x, y, vx, vy */
static void arm_outputs(const double *A, const double *xv, double *out)
{
    double jm[10];
    for (int i = 0; i < 8; i++)
        out[i] = xv[i];
    joint_maps(A, xv, jm);
    out[8] = jm[0];
    out[9] = jm[3];
    out[10] = jm[6];
    out[11] = jm[7];
    tool_from_maps(A, jm, xv + 4, out + 12);
}

/*
 * integration.Arm.step_unchecked: n ROS2 sub-steps of length hs with the forces f (4) and
 * the tool force f[4], f[5] held; then the valid-range guard.
 *   xv: strokes (4) and velocities (4), in/out (written only when finite)
 *   out: the 16 outputs of the new state (arm_outputs); when the result is not finite, the
 *        non-finite state in out[0..7] and 1 is returned (xv unchanged)
 */
static int bh_arm_step(const double *A, double *xv, const double *f, double hs, int n, double *out)
{
    double x[4], v[4], xn[4], vn[4];
    for (int i = 0; i < 4; i++) {
        x[i] = xv[i];
        v[i] = xv[4 + i];
    }
    for (int s = 0; s < n; s++) {
        ros2_step(A, x, v, f, f + 4, hs, xn, vn);
        for (int i = 0; i < 4; i++) {
            x[i] = xn[i];
            v[i] = vn[i];
        }
    }
    int finite = 1;
    for (int i = 0; i < 4; i++)
        finite = finite && isfinite(x[i]) && isfinite(v[i]);
    if (!finite) {
        for (int i = 0; i < 4; i++) {
            out[i] = x[i];
            out[4 + i] = v[i];
        }
        return 1;
    }
    for (int i = 0; i < 4; i++) {
        double lo = A[A_VALID + 2 * i], hi = A[A_VALID + 2 * i + 1];
        if (x[i] < lo) {
            x[i] = lo;
            v[i] = 0.0 > v[i] ? 0.0 : v[i];
        } else if (x[i] > hi) {
            x[i] = hi;
            v[i] = 0.0 < v[i] ? 0.0 : v[i];
        }
    }
    for (int i = 0; i < 4; i++) {
        xv[i] = x[i];
        xv[4 + i] = v[i];
    }
    arm_outputs(A, xv, out);
    return 0;
}

/* the 16 outputs of a state (Arm.outputs) */

/* kinematics.tool_kernel: tool x, y, vx, vy at strokes x and velocities v */
static void bh_tool(const double *A, const double *x, const double *v, double *out)
{
    double jm[10];
    joint_maps(A, x, jm);
    tool_from_maps(A, jm, v, out);
}

/* integration.Arm.holding_forces: G - J_t^T f_tool at the state xv */
static void bh_arm_holding(const double *A, const double *xv, const double *ft, double *out)
{
    Terms T;
    terms(A, xv, xv + 4, &T);
    for (int i = 0; i < 4; i++)
        out[i] = T.G[i] - (T.jt[i][0] * ft[0] + T.jt[i][1] * ft[1]);
}

/* ======================================================================= reference system */
/*
 * The monolithic reference's right-hand side (cosim/reference.py: ReferenceSimulation.rhs),
 * state [hpu(4) | drive_0 | ... | drive_3 | x(4) v(4) | load], with the power unit's and the
 * loads' continuous forms transcribed like the rest of this file.
 */

/* Python's max(a, b) and min(a, b) for floats: the first argument unless the second
 * compares greater (smaller); the same result for signed zeros and NaN */
static double py_max(double a, double b)
{
    return b > a ? b : a;
}

static double py_min(double a, double b)
{
    return b < a ? b : a;
}

/* power-unit block of the continuous form: the U_ block, then w = 2 pi f_swash and zeta */
enum { U_W = U_N, U_ZETA, U_NC };

/* power_unit.PowerUnit.derivatives: y = p_s, alpha, alpha_dot, z */
static void bh_pump_derivatives(const double *P, const double *y, double q_load, double *dy)
{
    double beta[D_N];
    pump_beta(P, beta);
    const double ps = y[0], al = y[1], ad_ = y[2], z = y[3];
    double e = P[U_PCMD] - ps;
    double u_raw = P[U_KP] * e + z;
    double u = py_min(py_max(u_raw, 0.0), 1.0);
    double w = P[U_W];
    double q_p = P[U_QMAX] * py_min(py_max(al, 0.0), 1.0);
    double rel = ps > P[U_PREL] ? -P[U_G] * (ps - P[U_PREL]) : 0.0;
    double dps = bulk_modulus(beta, ps) / P[U_VC] * (q_p - q_load - P[U_CL] * ps + rel);
    double dz = P[U_KI] * e;
    if (((u_raw >= 1.0 || z >= 1.0) && e > 0.0) || ((u_raw <= 0.0 || z <= 0.0) && e < 0.0))
        dz = 0.0;
    dy[0] = dps;
    dy[1] = ad_;
    dy[2] = w * w * (u - al) - 2.0 * P[U_ZETA] * w * ad_;
    dy[3] = dz;
}

/* load blocks (cosim/reference.py: ReferenceSimulation._load_block): the kind first */
enum { L_NONE = 0, L_CHAIN = 1, L_PALLET = 2 };
enum { LC_DENSITY = 1, LC_G, LC_GROUND_Y, LC_LENGTH, LC_N };
enum { LP_K = 1, LP_C, LP_L0, LP_YREST, LP_CG, LP_RAMP, LP_GK, LP_MASS, LP_G, LP_N };

/* loads.PalletLoad.tension */
static double pallet_tension(const double *L, double tool_y, double tool_vy, double y, double v)
{
    double s = tool_y - y - L[LP_L0];
    if (s <= 0.0)
        return 0.0;
    double t = L[LP_K] * s + L[LP_C] * (tool_vy - v);
    return t > 0.0 ? t : 0.0;
}

/* loads.PalletLoad.ground_force */
static double pallet_ground(const double *L, double y, double v)
{
    double pen = L[LP_YREST] - y;
    if (pen <= 0.0)
        return 0.0;
    double c = pen >= L[LP_RAMP] ? L[LP_CG] : L[LP_CG] * pen / L[LP_RAMP];
    double n = L[LP_GK] * pen - c * v;
    return n > 0.0 ? n : 0.0;
}

/* reference._LoadODE.force: tool = x, y, vx, vy; yl the load's states */
static void bh_load_force(const double *L, const double *tool, const double *yl, double *ft)
{
    int kind = (int)L[0];
    if (kind == L_PALLET) {
        ft[0] = 0.0;
        ft[1] = -pallet_tension(L, tool[1], tool[3], yl[0], yl[1]);
    } else if (kind == L_CHAIN) {
        /* loads.ChainLoad.force with lifted_length */
        double l = py_min(py_max(tool[1] - L[LC_GROUND_Y], 0.0), L[LC_LENGTH]);
        ft[0] = 0.0;
        ft[1] = -L[LC_DENSITY] * L[LC_G] * l;
    } else {
        ft[0] = 0.0;
        ft[1] = 0.0;
    }
}

/* reference._LoadODE.derivatives (loads.PalletLoad.rhs) */
static void bh_load_derivatives(const double *L, const double *tool, const double *yl,
                                double *dyl)
{
    double y = yl[0], v = yl[1];
    dyl[0] = v;
    dyl[1] = (pallet_tension(L, tool[1], tool[3], y, v) + pallet_ground(L, y, v)) / L[LP_MASS]
             - L[LP_G];
}

typedef struct {
    int n;            /* number of states */
    int off[4];       /* first state of each drive */
    int ix, il, nl;   /* first stroke, first load state, number of load states */
    const double *pu, *drv[4], *arm, *load;
    double u[4];      /* held (delayed) valve commands */
    PyObject *refs[7];
} System;

/* reference.ReferenceSimulation.rhs (its compiled form _rhs_native) */
static void bh_system_rhs(const System *S, const double *y, double *dy)
{
    const int ix = S->ix;
    const double p_s = y[0];
    double forces[4], out[2], tool[4], ft[2];
    double q_s = 0.0;
    for (int i = 0; i < 4; i++) {
        bh_drive_derivatives(S->drv[i], y + S->off[i], S->u[i], p_s, y[ix + i], y[ix + 4 + i],
                             dy + S->off[i], out);
        forces[i] = out[0];
        q_s += out[1];
    }
    bh_pump_derivatives(S->pu, y, q_s, dy);
    bh_tool(S->arm, y + ix, y + ix + 4, tool);
    bh_load_force(S->load, tool, y + S->il, ft);
    for (int i = 0; i < 4; i++)
        dy[ix + i] = y[ix + 4 + i];
    bh_arm_accel(S->arm, y + ix, y + ix + 4, forces, ft, dy + ix + 4);
    if (S->nl)
        bh_load_derivatives(S->load, tool, y + S->il, dy + S->il);
}

/* ======================================================================= Radau IIA */
/*
 * The implicit Radau IIA method of order 5 (3 stages) as scipy.integrate.Radau implements it
 * (scipy/integrate/_ivp/radau.py, Hairer & Wanner, Solving ODEs II, IV.8): the same
 * constants, the simplified Newton iteration on the transformed system with one real and one
 * complex LU factorisation, the same convergence test, error estimate, step-size controller
 * and policy of Jacobian reuse, the Jacobian by scipy's adaptive forward differences
 * (common.num_jac, dense form) with its persistent increments. Not bit-identical to scipy
 * (LAPACK's LU and BLAS's norms sum in another order). It continues across a sample boundary
 * as the reference does with scipy: a new t_bound, the derivative re-evaluated for the new
 * held commands, step size, Jacobian, LU factors and the dense output kept.
 * One deviation: a non-finite error norm (scipy would accept the step) rejects the step and
 * halves it; a non-finite state or derivative after an accepted step is a failure.
 */
#define S6 2.449489742783178098
static const double RC[3] = {(4.0 - S6) / 10.0, (4.0 + S6) / 10.0, 1.0};
static const double RE[3] = {(-13.0 - 7.0 * S6) / 3.0, (-13.0 + 7.0 * S6) / 3.0, -1.0 / 3.0};
static const double RT[3][3] = {
    {0.09443876248897524, -0.14125529502095421, 0.03002919410514742},
    {0.25021312296533332, 0.20412935229379994, -0.38294211275726192},
    {1.0, 1.0, 0.0}};
static const double RTI[3][3] = {
    {4.17871859155190428, 0.32768282076106237, 0.52337644549944951},
    {-4.17871859155190428, -0.32768282076106237, 0.47662355450055044},
    {0.50287263494578682, -2.57192694985560522, 0.59603920482822492}};
static const double RP[3][3] = {
    {13.0 / 3.0 + 7.0 * S6 / 3.0, -23.0 / 3.0 - 22.0 * S6 / 3.0, 10.0 / 3.0 + 5.0 * S6},
    {13.0 / 3.0 - 7.0 * S6 / 3.0, -23.0 / 3.0 + 22.0 * S6 / 3.0, 10.0 / 3.0 - 5.0 * S6},
    {1.0 / 3.0, -8.0 / 3.0, 10.0 / 3.0}};
#define NEWTON_MAXITER 6
#define MIN_FACTOR 0.2
#define MAX_FACTOR 10.0
#define R_EPS 2.220446049250313e-16

enum { RD_OK = 0, RD_TOO_SMALL = 1, RD_NOT_FINITE = 2, RD_TOO_MANY = 3, RD_BUDGET = 4 };

typedef struct {
    System *S;
    PyObject *sys_ref;
    int n, started, lu_ok, current_jac, have_sol, have_old, have_factor;
    double t, t_bound, rtol, h_abs, h_abs_old, error_norm_old, newton_tol, step_size;
    double mu_real, mu_re, mu_im; /* MU_REAL, MU_COMPLEX */
    double t_old, t_sol;          /* the interval of the dense output */
    long nfev, njev, nlu, nstep, nreject;
    /* work arrays, all inside one allocation */
    double *y, *f, *atol, *J, *LUr, *LUcr, *LUci, *factor, *Z, *W, *F, *Q, *y_old, *scale,
        *tmp, *tmp2, *fr, *fcr, *fci, *fnew, *diff;
    int *pr, *pc;
} Radau;

static int all_finite(const double *x, int n)
{
    for (int i = 0; i < n; i++)
        if (!isfinite(x[i]))
            return 0;
    return 1;
}

static void r_fun(Radau *R, const double *y, double *out)
{
    R->nfev++;
    bh_system_rhs(R->S, y, out);
}

/* LU with partial pivoting (as LAPACK's getf2), in place, row major; a zero pivot is left
 * in place (the solve then gives non-finite values, caught by the callers' checks) */
static void lu_real(double *A, int n, int *piv)
{
    for (int k = 0; k < n; k++) {
        int p = k;
        double m = fabs(A[k * n + k]);
        for (int i = k + 1; i < n; i++)
            if (fabs(A[i * n + k]) > m) {
                m = fabs(A[i * n + k]);
                p = i;
            }
        piv[k] = p;
        if (p != k)
            for (int j = 0; j < n; j++) {
                double s = A[k * n + j];
                A[k * n + j] = A[p * n + j];
                A[p * n + j] = s;
            }
        double inv = 1.0 / A[k * n + k];
        for (int i = k + 1; i < n; i++) {
            double l = A[i * n + k] * inv;
            A[i * n + k] = l;
            if (l != 0.0)
                for (int j = k + 1; j < n; j++)
                    A[i * n + j] -= l * A[k * n + j];
        }
    }
}

static void solve_real(const double *A, int n, const int *piv, double *b)
{
    for (int k = 0; k < n; k++) {
        int p = piv[k];
        if (p != k) {
            double s = b[k];
            b[k] = b[p];
            b[p] = s;
        }
    }
    for (int i = 1; i < n; i++) {
        double s = b[i];
        for (int j = 0; j < i; j++)
            s -= A[i * n + j] * b[j];
        b[i] = s;
    }
    for (int i = n - 1; i >= 0; i--) {
        double s = b[i];
        for (int j = i + 1; j < n; j++)
            s -= A[i * n + j] * b[j];
        b[i] = s / A[i * n + i];
    }
}

/* the same for a complex matrix held as real and imaginary parts; pivots by |re| + |im|
 * (as LAPACK's zgetf2 through izamax) */
static void lu_complex(double *Ar, double *Ai, int n, int *piv)
{
    for (int k = 0; k < n; k++) {
        int p = k;
        double m = fabs(Ar[k * n + k]) + fabs(Ai[k * n + k]);
        for (int i = k + 1; i < n; i++) {
            double a = fabs(Ar[i * n + k]) + fabs(Ai[i * n + k]);
            if (a > m) {
                m = a;
                p = i;
            }
        }
        piv[k] = p;
        if (p != k)
            for (int j = 0; j < n; j++) {
                double s = Ar[k * n + j];
                Ar[k * n + j] = Ar[p * n + j];
                Ar[p * n + j] = s;
                s = Ai[k * n + j];
                Ai[k * n + j] = Ai[p * n + j];
                Ai[p * n + j] = s;
            }
        double pr = Ar[k * n + k], pi = Ai[k * n + k];
        double d = pr * pr + pi * pi;
        double ir = pr / d, ii = -pi / d;
        for (int i = k + 1; i < n; i++) {
            double ar = Ar[i * n + k], ai = Ai[i * n + k];
            double lr = ar * ir - ai * ii, li = ar * ii + ai * ir;
            Ar[i * n + k] = lr;
            Ai[i * n + k] = li;
            if (lr != 0.0 || li != 0.0)
                for (int j = k + 1; j < n; j++) {
                    double br = Ar[k * n + j], bi = Ai[k * n + j];
                    Ar[i * n + j] -= lr * br - li * bi;
                    Ai[i * n + j] -= lr * bi + li * br;
                }
        }
    }
}

static void solve_complex(const double *Ar, const double *Ai, int n, const int *piv,
                          double *br, double *bi)
{
    for (int k = 0; k < n; k++) {
        int p = piv[k];
        if (p != k) {
            double s = br[k];
            br[k] = br[p];
            br[p] = s;
            s = bi[k];
            bi[k] = bi[p];
            bi[p] = s;
        }
    }
    for (int i = 1; i < n; i++) {
        double sr = br[i], si = bi[i];
        for (int j = 0; j < i; j++) {
            double ar = Ar[i * n + j], ai = Ai[i * n + j];
            sr -= ar * br[j] - ai * bi[j];
            si -= ar * bi[j] + ai * br[j];
        }
        br[i] = sr;
        bi[i] = si;
    }
    for (int i = n - 1; i >= 0; i--) {
        double sr = br[i], si = bi[i];
        for (int j = i + 1; j < n; j++) {
            double ar = Ar[i * n + j], ai = Ai[i * n + j];
            sr -= ar * br[j] - ai * bi[j];
            si -= ar * bi[j] + ai * br[j];
        }
        double ar = Ar[i * n + i], ai = Ai[i * n + i];
        double d = ar * ar + ai * ai;
        br[i] = (sr * ar + si * ai) / d;
        bi[i] = (si * ar - sr * ai) / d;
    }
}

/* both factorisations of the iteration matrices MU / h I - J */
static void r_factorise(Radau *R, double h)
{
    const int n = R->n, nn = n * n;
    const double mr = R->mu_real / h, cr = R->mu_re / h, ci = R->mu_im / h;
    for (int k = 0; k < nn; k++) {
        R->LUr[k] = -R->J[k];
        R->LUcr[k] = -R->J[k];
        R->LUci[k] = 0.0;
    }
    for (int i = 0; i < n; i++) {
        R->LUr[i * n + i] += mr;
        R->LUcr[i * n + i] += cr;
        R->LUci[i * n + i] = ci;
    }
    lu_real(R->LUr, n, R->pr);
    lu_complex(R->LUcr, R->LUci, n, R->pc);
    R->nlu += 2;
    R->lu_ok = 1;
}

/* argmax of |d| over i (numpy.argmax: the first maximum; a NaN wins) */
static int argmax_abs(const double *d, int n)
{
    int best = 0;
    double m = fabs(d[0]);
    if (isnan(m))
        return 0;
    for (int i = 1; i < n; i++) {
        double a = fabs(d[i]);
        if (isnan(a))
            return i;
        if (a > m) {
            m = a;
            best = i;
        }
    }
    return best;
}

/* common.num_jac / _dense_num_jac at (y, f) with threshold atol into R->J (row major) */
static void r_num_jac(Radau *R, const double *y, const double *f)
{
    const int n = R->n;
    const double REJECT = pow(R_EPS, 0.875), SMALL = pow(R_EPS, 0.75), BIG = pow(R_EPS, 0.25);
    const double MINF = 1e3 * R_EPS;
    double *fac = R->factor, *yp = R->tmp, *fn = R->fnew, *dcol = R->diff;
    R->njev++;
    if (!R->have_factor) {
        for (int j = 0; j < n; j++)
            fac[j] = sqrt(R_EPS);
        R->have_factor = 1;
    }
    for (int j = 0; j < n; j++)
        yp[j] = y[j];
    for (int j = 0; j < n; j++) {
        double fs = f[j] >= 0.0 ? 1.0 : -1.0;
        double ay = fabs(y[j]);
        double ys = fs * (isnan(ay) ? ay : (R->atol[j] > ay ? R->atol[j] : ay));
        double h = (y[j] + fac[j] * ys) - y[j];
        while (h == 0.0) {
            fac[j] *= 10.0;
            h = (y[j] + fac[j] * ys) - y[j];
        }
        yp[j] = y[j] + h;
        r_fun(R, yp, fn);
        yp[j] = y[j];
        for (int i = 0; i < n; i++)
            dcol[i] = fn[i] - f[i];
        int mi = argmax_abs(dcol, n);
        double max_diff = fabs(dcol[mi]);
        double scale = py_max(fabs(f[mi]), fabs(fn[mi]));
        if (max_diff < REJECT * scale) {
            double new_factor = 10.0 * fac[j];
            double h_new = (y[j] + new_factor * ys) - y[j];
            double *d2 = R->tmp2;
            yp[j] = y[j] + h_new;
            r_fun(R, yp, fn);
            yp[j] = y[j];
            for (int i = 0; i < n; i++)
                d2[i] = fn[i] - f[i];
            int mi2 = argmax_abs(d2, n);
            double max_diff_new = fabs(d2[mi2]);
            double scale_new = py_max(fabs(f[mi2]), fabs(fn[mi2]));
            if (max_diff * scale_new < max_diff_new * scale) {
                fac[j] = new_factor;
                h = h_new;
                for (int i = 0; i < n; i++)
                    dcol[i] = d2[i];
                scale = scale_new;
                max_diff = max_diff_new;
            }
        }
        for (int i = 0; i < n; i++)
            R->J[i * n + j] = dcol[i] / h;
        if (max_diff < SMALL * scale)
            fac[j] *= 10.0;
        else if (max_diff > BIG * scale)
            fac[j] *= 0.1;
        if (!(fac[j] >= MINF))   /* numpy.maximum: NaN stays NaN */
            fac[j] = isnan(fac[j]) ? fac[j] : MINF;
    }
}

/* radau.predict_factor; have_old: h_abs_old and error_norm_old are not None */
static double predict_factor(double h_abs, double h_abs_old, double error_norm,
                             double error_norm_old, int have_old)
{
    double multiplier;
    if (!have_old || error_norm == 0.0)
        multiplier = 1.0;
    else
        multiplier = h_abs / h_abs_old * pow(error_norm_old / error_norm, 0.25);
    return (multiplier < 1.0 ? multiplier : 1.0) * pow(error_norm, -0.25);
}

/* radau.solve_collocation_system: Z (3 x n) from the guess in Z; returns converged */
static int r_collocation(Radau *R, double h, int *n_iter, double *rate_out, int *have_rate)
{
    const int n = R->n;
    const double tol = R->newton_tol;
    const double m_real = R->mu_real / h, mcr = R->mu_re / h, mci = R->mu_im / h;
    double *Z = R->Z, *W = R->W, *F = R->F, *sc = R->scale;
    double *fr = R->fr, *fcr = R->fcr, *fci = R->fci;
    for (int j = 0; j < n; j++)
        for (int i = 0; i < 3; i++)
            W[i * n + j] = RTI[i][0] * Z[j] + RTI[i][1] * Z[n + j] + RTI[i][2] * Z[2 * n + j];
    double dW_norm_old = 0.0, rate = 0.0;
    int have_old = 0, hr = 0, converged = 0, k;
    for (k = 0; k < NEWTON_MAXITER; k++) {
        *n_iter = k + 1;
        for (int i = 0; i < 3; i++) {
            double *yp = R->tmp;
            for (int j = 0; j < n; j++)
                yp[j] = R->y[j] + Z[i * n + j];
            r_fun(R, yp, F + i * n);
        }
        if (!all_finite(F, 3 * n))
            break;
        for (int j = 0; j < n; j++) {
            double f0 = F[j], f1 = F[n + j], f2 = F[2 * n + j];
            fr[j] = f0 * RTI[0][0] + f1 * RTI[0][1] + f2 * RTI[0][2] - m_real * W[j];
            /* TI_COMPLEX = TI[1] + 1j TI[2]; M_complex (W1 + 1j W2) */
            double sr = f0 * RTI[1][0] + f1 * RTI[1][1] + f2 * RTI[1][2];
            double si = f0 * RTI[2][0] + f1 * RTI[2][1] + f2 * RTI[2][2];
            double w1 = W[n + j], w2 = W[2 * n + j];
            fcr[j] = sr - (mcr * w1 - mci * w2);
            fci[j] = si - (mcr * w2 + mci * w1);
        }
        solve_real(R->LUr, n, R->pr, fr);
        solve_complex(R->LUcr, R->LUci, n, R->pc, fcr, fci);
        double s = 0.0;
        for (int j = 0; j < n; j++) {
            double a = fr[j] / sc[j], b = fcr[j] / sc[j], c = fci[j] / sc[j];
            s += a * a + b * b + c * c;
        }
        double dW_norm = sqrt(s) / sqrt(3.0 * n);
        if (have_old) {
            rate = dW_norm / dW_norm_old;
            hr = 1;
        }
        if (hr && (rate >= 1.0
                   || pow(rate, NEWTON_MAXITER - k) / (1.0 - rate) * dW_norm > tol))
            break;
        for (int j = 0; j < n; j++) {
            W[j] += fr[j];
            W[n + j] += fcr[j];
            W[2 * n + j] += fci[j];
        }
        for (int j = 0; j < n; j++)
            for (int i = 0; i < 3; i++)
                Z[i * n + j] = RT[i][0] * W[j] + RT[i][1] * W[n + j] + RT[i][2] * W[2 * n + j];
        if (dW_norm == 0.0 || (hr && rate / (1.0 - rate) * dW_norm < tol)) {
            converged = 1;
            break;
        }
        dW_norm_old = dW_norm;
        have_old = 1;
    }
    *rate_out = rate;
    *have_rate = hr;
    return converged;
}

/* Radau._step_impl; returns RD_OK, RD_TOO_SMALL or RD_NOT_FINITE */
/* the Newton iteration's starting guess Z0 = sol(t + h C) - y from the last step's dense
 * output (scipy: Z0 = self.sol(t + h * C).T - y), zero before the first step */
static void r_guess(const Radau *R, double t, double h, const double *y, double *Z)
{
    const int n = R->n;
    if (R->have_sol) {
        double span = R->t_sol - R->t_old;
        for (int i = 0; i < 3; i++) {
            double x = (t + h * RC[i] - R->t_old) / span;
            double p1 = x, p2 = x * x, p3 = x * x * x;
            for (int j = 0; j < n; j++)
                Z[i * n + j] = (R->Q[3 * j] * p1 + R->Q[3 * j + 1] * p2
                                + R->Q[3 * j + 2] * p3 + R->y_old[j]) - y[j];
        }
    } else {
        for (int k = 0; k < 3 * n; k++)
            Z[k] = 0.0;
    }
}

static int r_step(Radau *R)
{
    const int n = R->n;
    const double t = R->t, rtol = R->rtol;
    double *y = R->y, *Z = R->Z, *sc = R->scale;
    const double min_step = 10.0 * fabs(nextafter(t, INFINITY) - t);
    double h_abs, h_abs_old = 0.0, error_norm_old = 0.0;
    int have_old;
    if (R->h_abs < min_step) {
        h_abs = min_step;
        have_old = 0;
    } else {
        h_abs = R->h_abs;
        have_old = R->have_old;
        h_abs_old = R->h_abs_old;
        error_norm_old = R->error_norm_old;
    }
    int rejected = 0, n_iter = 0, have_rate = 0;
    double t_new, h, error_norm = 0.0, safety = 0.0, rate = 0.0;
    double *err = R->fr, *ze = R->fnew, *y_new = R->tmp2;
    for (;;) {
        if (h_abs < min_step)
            return RD_TOO_SMALL;
        h = h_abs;
        t_new = t + h;
        if (t_new - R->t_bound > 0.0)
            t_new = R->t_bound;
        h = t_new - t;
        h_abs = fabs(h);
        r_guess(R, t, h, y, Z);
        for (int j = 0; j < n; j++)
            sc[j] = R->atol[j] + fabs(y[j]) * rtol;
        int converged = 0;
        for (;;) {
            if (!R->lu_ok)
                r_factorise(R, h);
            converged = r_collocation(R, h, &n_iter, &rate, &have_rate);
            if (converged || R->current_jac)
                break;
            r_num_jac(R, y, R->f);
            R->current_jac = 1;
            R->lu_ok = 0;
            /* the next attempt starts again from the guess */
            r_guess(R, t, h, y, Z);
        }
        if (!converged) {
            h_abs *= 0.5;
            R->lu_ok = 0;
            R->nreject++;
            continue;
        }
        for (int j = 0; j < n; j++) {
            y_new[j] = y[j] + Z[2 * n + j];
            ze[j] = (Z[j] * RE[0] + Z[n + j] * RE[1] + Z[2 * n + j] * RE[2]) / h;
            err[j] = R->f[j] + ze[j];
        }
        solve_real(R->LUr, n, R->pr, err);
        for (int j = 0; j < n; j++) {
            double a = fabs(y[j]), b = fabs(y_new[j]);
            sc[j] = R->atol[j] + (b > a ? b : a) * rtol;
        }
        double s = 0.0;
        for (int j = 0; j < n; j++) {
            double e = err[j] / sc[j];
            s += e * e;
        }
        error_norm = sqrt(s) / sqrt((double)n);
        safety = 0.9 * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + n_iter);
        if (rejected && error_norm > 1.0) {
            double *yp = R->tmp, *fe = R->F;
            for (int j = 0; j < n; j++)
                yp[j] = y[j] + err[j];
            r_fun(R, yp, fe);
            for (int j = 0; j < n; j++)
                err[j] = fe[j] + ze[j];
            solve_real(R->LUr, n, R->pr, err);
            s = 0.0;
            for (int j = 0; j < n; j++) {
                double e = err[j] / sc[j];
                s += e * e;
            }
            error_norm = sqrt(s) / sqrt((double)n);
        }
        if (!isfinite(error_norm)) {
            h_abs *= 0.5;
            R->lu_ok = 0;
            rejected = 1;
            R->nreject++;
            continue;
        }
        if (error_norm > 1.0) {
            double factor = predict_factor(h_abs, h_abs_old, error_norm, error_norm_old,
                                           have_old);
            double sf = safety * factor;
            h_abs *= sf > MIN_FACTOR ? sf : MIN_FACTOR;
            R->lu_ok = 0;
            rejected = 1;
            R->nreject++;
        } else {
            break;
        }
    }
    if (!all_finite(y_new, n))
        return RD_NOT_FINITE;
    int recompute_jac = n_iter > 2 && have_rate && rate > 1e-3;
    double factor = predict_factor(h_abs, h_abs_old, error_norm, error_norm_old, have_old);
    factor = safety * factor;
    if (factor > MAX_FACTOR)
        factor = MAX_FACTOR;
    if (!recompute_jac && factor < 1.2)
        factor = 1.0;
    else
        R->lu_ok = 0;
    for (int j = 0; j < n; j++) {
        R->y_old[j] = y[j];
        y[j] = y_new[j];
        /* Q = Z^T P */
        for (int k = 0; k < 3; k++)
            R->Q[3 * j + k] = Z[j] * RP[0][k] + Z[n + j] * RP[1][k] + Z[2 * n + j] * RP[2][k];
    }
    r_fun(R, y, R->f);
    if (!all_finite(R->f, n))
        return RD_NOT_FINITE;
    if (recompute_jac) {
        r_num_jac(R, y, R->f);
        R->current_jac = 1;
    } else {
        R->current_jac = 0;
    }
    R->h_abs_old = R->h_abs;
    R->error_norm_old = error_norm;
    R->have_old = 1;
    R->h_abs = h_abs * factor;
    R->t_old = t;
    R->t_sol = t_new;
    R->have_sol = 1;
    R->t = t_new;
    R->step_size = fabs(t_new - t);
    R->nstep++;
    return RD_OK;
}

/* a new t_bound (ReferenceSimulation._integrate): the derivative at the start re-evaluated
 * (on the first call also the first Jacobian, as Radau.__init__) */
static int r_begin(Radau *R, double t_bound)
{
    R->t_bound = t_bound;
    if (!R->started) {
        r_fun(R, R->y, R->f);
        if (!all_finite(R->f, R->n))
            return RD_NOT_FINITE;
        r_num_jac(R, R->y, R->f);
        R->current_jac = 1;
        R->started = 1;
    } else {
        r_fun(R, R->y, R->f);
        if (!all_finite(R->f, R->n))
            return RD_NOT_FINITE;
    }
    return RD_OK;
}

/* steps until t_bound (OdeSolver.step until finished): RD_OK there, RD_BUDGET after
 * max_steps steps short of it, or the failure */
static int r_run(Radau *R, long max_steps)
{
    for (long k = 0; !(R->t - R->t_bound >= 0.0); k++) {
        if (k >= max_steps)
            return RD_BUDGET;
        int rc = r_step(R);
        if (rc != RD_OK)
            return rc;
    }
    return RD_OK;
}

/* ======================================================================= Python binding */
/*
 * Parameter blocks are capsules owning a copy of a sequence of floats (block(seq)); states and
 * inputs are Python floats; the reference passes the addresses of its numpy buffers (ints)
 * for the functions named *_into. No checks beyond the argument types: the Python callers
 * check the values (components/drive.py, components/mechanics/integration.py).
 */
static const char CAPSULE[] = "backhoe.kernels.block";

static void block_free(PyObject *cap)
{
    free(PyCapsule_GetPointer(cap, CAPSULE));
}

static PyObject *py_block(PyObject *self, PyObject *seq)
{
    (void)self;
    PyObject *fast = PySequence_Tuple(seq);
    if (!fast)
        return NULL;
    Py_ssize_t n = PyTuple_Size(fast);
    double *b = malloc(sizeof(double) * (size_t)(n > 0 ? n : 1));
    if (!b) {
        Py_DECREF(fast);
        return PyErr_NoMemory();
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        b[i] = PyFloat_AsDouble(PyTuple_GetItem(fast, i));
        if (b[i] == -1.0 && PyErr_Occurred()) {
            free(b);
            Py_DECREF(fast);
            return NULL;
        }
    }
    Py_DECREF(fast);
    PyObject *cap = PyCapsule_New(b, CAPSULE, block_free);
    if (!cap)
        free(b);
    return cap;
}

static const double *get_block(PyObject *o)
{
    return (const double *)PyCapsule_GetPointer(o, CAPSULE);
}

static int get_doubles(PyObject *const *args, Py_ssize_t n, double *out)
{
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(args[i]);
        if (out[i] == -1.0 && PyErr_Occurred())
            return -1;
    }
    return 0;
}

static int tuple_doubles(PyObject *t, Py_ssize_t n, double *out, const char *what)
{
    int list = PyList_Check(t);
    if (!(list || PyTuple_Check(t)) || (list ? PyList_Size(t) : PyTuple_Size(t)) != n) {
        PyErr_Format(PyExc_TypeError, "%s: expected a tuple or list of %d floats", what,
                     (int)n);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(list ? PyList_GetItem(t, i) : PyTuple_GetItem(t, i));
        if (out[i] == -1.0 && PyErr_Occurred())
            return -1;
    }
    return 0;
}

static PyObject *float_tuple(const double *v, Py_ssize_t n, int lead, int flag)
{
    PyObject *t = PyTuple_New(n + lead);
    if (!t)
        return NULL;
    if (lead)
        PyTuple_SetItem(t, 0, PyBool_FromLong(flag));
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *f = PyFloat_FromDouble(v[i]);
        if (!f) {
            Py_DECREF(t);
            return NULL;
        }
        PyTuple_SetItem(t, i + lead, f);
    }
    return t;
}

static int nargs_is(Py_ssize_t nargs, Py_ssize_t want, const char *name)
{
    if (nargs != want) {
        PyErr_Format(PyExc_TypeError, "%s() takes %d arguments (%d given)", name, (int)want,
                     (int)nargs);
        return 0;
    }
    return 1;
}

/* drive_step(P, ad, bd, s0, s1, s2, p_a, p_b, u, n, hs, p_s, x, v)
 *   u: one float for every sub-step, or a tuple or list of n floats
 *   -> (not_finite, vol_s, vol_t, vol_c, impulse, s0, s1, s2, p_a, p_b) */
static PyObject *py_drive_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (!nargs_is(nargs, 14, "drive_step"))
        return NULL;
    const double *P = get_block(args[0]), *ad = get_block(args[1]), *bd = get_block(args[2]);
    if (!P || !ad || !bd)
        return NULL;
    double st[5], in[4], out[9];
    if (get_doubles(args + 3, 5, st) < 0)
        return NULL;
    long n = PyLong_AsLong(args[9]);
    if (n == -1 && PyErr_Occurred())
        return NULL;
    if (n < 1) {
        PyErr_SetString(PyExc_ValueError, "drive_step: n must be >= 1");
        return NULL;
    }
    if (get_doubles(args + 10, 4, in) < 0)
        return NULL;
    double one, *uk = &one;
    if (PyTuple_Check(args[8]) || PyList_Check(args[8])) {
        uk = malloc(sizeof(double) * (size_t)n);
        if (!uk)
            return PyErr_NoMemory();
        if (tuple_doubles(args[8], n, uk, "drive_step u") < 0) {
            free(uk);
            return NULL;
        }
    } else {
        one = PyFloat_AsDouble(args[8]);
        if (one == -1.0 && PyErr_Occurred())
            return NULL;
        if (n > 1) {
            uk = malloc(sizeof(double) * (size_t)n);
            if (!uk)
                return PyErr_NoMemory();
            for (long k = 0; k < n; k++)
                uk[k] = one;
        }
    }
    int bad = bh_drive_step(P, ad, bd, st, uk, (int)n, in[0], in[1], in[2], in[3], out);
    if (uk != &one)
        free(uk);
    return float_tuple(out, 9, 1, bad);
}

/* drive_derivatives_into(P, y_address, u, p_s, x, v, dy_address) -> (force, q_s) */
static PyObject *py_drive_derivatives_into(PyObject *self, PyObject *const *args,
                                           Py_ssize_t nargs)
{
    (void)self;
    if (!nargs_is(nargs, 7, "drive_derivatives_into"))
        return NULL;
    const double *P = get_block(args[0]);
    if (!P)
        return NULL;
    const double *y = PyLong_AsVoidPtr(args[1]);
    double *dy = PyLong_AsVoidPtr(args[6]);
    double in[4], out[2];
    if (PyErr_Occurred() || get_doubles(args + 2, 4, in) < 0)
        return NULL;
    bh_drive_derivatives(P, y, in[0], in[1], in[2], in[3], dy, out);
    return float_tuple(out, 2, 0, 0);
}

/* arm_step(A, state (8-tuple), forces (6-tuple: 4 cylinders, tool x, y), hs, n)
 *   -> (not_finite, 16 outputs); when not finite, outputs 0..7 are the non-finite state */
static PyObject *py_arm_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (!nargs_is(nargs, 5, "arm_step"))
        return NULL;
    const double *A = get_block(args[0]);
    if (!A)
        return NULL;
    double xv[8], f[6], out[16];
    if (tuple_doubles(args[1], 8, xv, "arm_step state") < 0
        || tuple_doubles(args[2], 6, f, "arm_step forces") < 0)
        return NULL;
    double hs = PyFloat_AsDouble(args[3]);
    if (hs == -1.0 && PyErr_Occurred())
        return NULL;
    long n = PyLong_AsLong(args[4]);
    if (n == -1 && PyErr_Occurred())
        return NULL;
    int bad = bh_arm_step(A, xv, f, hs, (int)n, out);
    return float_tuple(out, bad ? 8 : 16, 1, bad);
}

/* arm_outputs(A, state) -> the 16 outputs */
static PyObject *py_arm_outputs(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (!nargs_is(nargs, 2, "arm_outputs"))
        return NULL;
    const double *A = get_block(args[0]);
    double xv[8], out[16];
    if (!A || tuple_doubles(args[1], 8, xv, "arm_outputs state") < 0)
        return NULL;
    arm_outputs(A, xv, out);
    return float_tuple(out, 16, 0, 0);
}

/* arm_holding(A, state, fx, fy) -> the 4 holding forces */
static PyObject *py_arm_holding(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (!nargs_is(nargs, 4, "arm_holding"))
        return NULL;
    const double *A = get_block(args[0]);
    double xv[8], ft[2], out[4];
    if (!A || tuple_doubles(args[1], 8, xv, "arm_holding state") < 0
        || get_doubles(args + 2, 2, ft) < 0)
        return NULL;
    bh_arm_holding(A, xv, ft, out);
    return float_tuple(out, 4, 0, 0);
}

/* tool_into(A, xv_address) -> (x, y, vx, vy) of the strokes and velocities at xv_address */
static PyObject *py_tool_into(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (!nargs_is(nargs, 2, "tool_into"))
        return NULL;
    const double *A = get_block(args[0]);
    const double *xv = PyLong_AsVoidPtr(args[1]);
    double out[4];
    if (!A || PyErr_Occurred())
        return NULL;
    bh_tool(A, xv, xv + 4, out);
    return float_tuple(out, 4, 0, 0);
}

/* arm_accel_into(A, xv_address, f0, f1, f2, f3, fx, fy, acc_address) */
static PyObject *py_arm_accel_into(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (!nargs_is(nargs, 9, "arm_accel_into"))
        return NULL;
    const double *A = get_block(args[0]);
    const double *xv = PyLong_AsVoidPtr(args[1]);
    double *acc = PyLong_AsVoidPtr(args[8]);
    double f[6];
    if (!A || PyErr_Occurred() || get_doubles(args + 2, 6, f) < 0)
        return NULL;
    bh_arm_accel(A, xv, xv + 4, f, f + 4, acc);
    Py_RETURN_NONE;
}

/* pump_step(P, d, p_s, alpha, alpha_dot, z, q_load, n, hs)
 *   -> (not_finite, p_s, alpha, alpha_dot, z, vol_pump) */
static PyObject *py_pump_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (!nargs_is(nargs, 9, "pump_step"))
        return NULL;
    const double *P = get_block(args[0]), *d = get_block(args[1]);
    if (!P || !d)
        return NULL;
    double st[5], out[5];
    if (get_doubles(args + 2, 5, st) < 0)
        return NULL;
    long n = PyLong_AsLong(args[7]);
    if (n == -1 && PyErr_Occurred())
        return NULL;
    double hs = PyFloat_AsDouble(args[8]);
    if (hs == -1.0 && PyErr_Occurred())
        return NULL;
    int bad = bh_pump_step(P, d, st, st[4], (int)n, hs, out);
    return float_tuple(out, 5, 1, bad);
}

/* ------------------------------------------------------------ reference system and Radau */
static const char SYSTEM[] = "backhoe.kernels.system";
static const char RADAU[] = "backhoe.kernels.radau";

static void system_free(PyObject *cap)
{
    System *S = PyCapsule_GetPointer(cap, SYSTEM);
    if (!S)
        return;
    for (int i = 0; i < 7; i++)
        Py_XDECREF(S->refs[i]);
    free(S);
}

static long get_long(PyObject *o, const char *what)
{
    long v = PyLong_AsLong(o);
    if (v == -1 && PyErr_Occurred())
        return -1;
    if (v < 0) {
        PyErr_Format(PyExc_ValueError, "system: %s must be >= 0", what);
        return -1;
    }
    return v;
}

/* system(pump_block, drive_blocks (4-tuple), arm_block, load_block, n, offsets (4-tuple),
 *        ix, il, nl) -> the reference's right-hand side (a capsule); the pump block is
 *        the pump_step block followed by w = 2 pi f_swash and zeta_swash, the load block
 *        (kind, parameters...) as cosim/reference.py makes it */
static PyObject *py_system(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (!nargs_is(nargs, 9, "system"))
        return NULL;
    PyObject *blocks[7] = {args[0], NULL, NULL, NULL, NULL, args[2], args[3]};
    if (!PyTuple_Check(args[1]) || PyTuple_Size(args[1]) != 4 || !PyTuple_Check(args[5])
        || PyTuple_Size(args[5]) != 4) {
        PyErr_SetString(PyExc_TypeError, "system: drive blocks and offsets must be 4-tuples");
        return NULL;
    }
    for (int i = 0; i < 4; i++)
        blocks[1 + i] = PyTuple_GetItem(args[1], i);
    const double *ptr[7];
    for (int i = 0; i < 7; i++) {
        ptr[i] = get_block(blocks[i]);
        if (!ptr[i])
            return NULL;
    }
    long n = get_long(args[4], "n"), ix = get_long(args[6], "ix");
    long il = get_long(args[7], "il"), nl = get_long(args[8], "nl");
    long off[4];
    for (int i = 0; i < 4; i++)
        off[i] = get_long(PyTuple_GetItem(args[5], i), "offset");
    if (PyErr_Occurred())
        return NULL;
    int kind = (int)ptr[6][0];
    if (ix + 8 > n || il + nl != n || nl != (kind == L_PALLET ? 2 : 0)
        || !(kind == L_NONE || kind == L_CHAIN || kind == L_PALLET)) {
        PyErr_SetString(PyExc_ValueError, "system: inconsistent state layout or load kind");
        return NULL;
    }
    System *S = calloc(1, sizeof(System));
    if (!S)
        return PyErr_NoMemory();
    S->n = (int)n;
    S->ix = (int)ix;
    S->il = (int)il;
    S->nl = (int)nl;
    for (int i = 0; i < 4; i++) {
        S->off[i] = (int)off[i];
        S->drv[i] = ptr[1 + i];
    }
    S->pu = ptr[0];
    S->arm = ptr[5];
    S->load = ptr[6];
    for (int i = 0; i < 7; i++) {
        Py_INCREF(blocks[i]);
        S->refs[i] = blocks[i];
    }
    PyObject *cap = PyCapsule_New(S, SYSTEM, system_free);
    if (!cap) {
        for (int i = 0; i < 7; i++)
            Py_DECREF(blocks[i]);
        free(S);
    }
    return cap;
}

static System *get_system(PyObject *o)
{
    return (System *)PyCapsule_GetPointer(o, SYSTEM);
}

/* system_set_u(system, u0, u1, u2, u3): the held valve commands */
static PyObject *py_system_set_u(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (!nargs_is(nargs, 5, "system_set_u"))
        return NULL;
    System *S = get_system(args[0]);
    double u[4];
    if (!S || get_doubles(args + 1, 4, u) < 0)
        return NULL;
    for (int i = 0; i < 4; i++)
        S->u[i] = u[i];
    Py_RETURN_NONE;
}

/* system_rhs_into(system, y_address, dy_address) */
static PyObject *py_system_rhs_into(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (!nargs_is(nargs, 3, "system_rhs_into"))
        return NULL;
    System *S = get_system(args[0]);
    const double *y = PyLong_AsVoidPtr(args[1]);
    double *dy = PyLong_AsVoidPtr(args[2]);
    if (!S || PyErr_Occurred())
        return NULL;
    bh_system_rhs(S, y, dy);
    Py_RETURN_NONE;
}

static void radau_free(PyObject *cap)
{
    Radau *R = PyCapsule_GetPointer(cap, RADAU);
    if (!R)
        return;
    Py_XDECREF(R->sys_ref);
    free(R->y);
    free(R->pr);
    free(R);
}

/* radau(system, t0, y0_address, rtol, atol_address, first_step) -> a solver (capsule);
 * y0 and atol are copied (system.n values each); nothing is evaluated before radau_advance */
static PyObject *py_radau(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (!nargs_is(nargs, 6, "radau"))
        return NULL;
    System *S = get_system(args[0]);
    if (!S)
        return NULL;
    const double *y0 = PyLong_AsVoidPtr(args[2]), *atol = PyLong_AsVoidPtr(args[4]);
    double t0 = PyFloat_AsDouble(args[1]), rtol = PyFloat_AsDouble(args[3]);
    double first = PyFloat_AsDouble(args[5]);
    if (PyErr_Occurred())
        return NULL;
    if (!(rtol > 0.0 && isfinite(rtol) && first > 0.0 && isfinite(first) && isfinite(t0))) {
        PyErr_SetString(PyExc_ValueError, "radau: rtol and first_step must be > 0, t0 finite");
        return NULL;
    }
    const int n = S->n;
    Radau *R = calloc(1, sizeof(Radau));
    /* y f atol factor y_old scale tmp tmp2 fr fcr fci fnew diff: 13 n; J LUr LUcr LUci: 4 n^2;
     * Z W F: 9 n; Q: 3 n */
    size_t nd = (size_t)n * 25 + (size_t)n * (size_t)n * 4;
    double *mem = malloc(sizeof(double) * (nd > 0 ? nd : 1));
    int *piv = malloc(sizeof(int) * (size_t)(2 * n + 1));
    if (!R || !mem || !piv) {
        free(R);
        free(mem);
        free(piv);
        return PyErr_NoMemory();
    }
    double *m = mem;
    double **slots[] = {&R->y, &R->f, &R->atol, &R->factor, &R->y_old, &R->scale, &R->tmp,
                        &R->tmp2, &R->fr, &R->fcr, &R->fci, &R->fnew, &R->diff};
    for (size_t i = 0; i < sizeof(slots) / sizeof(slots[0]); i++) {
        *slots[i] = m;
        m += n;
    }
    R->J = m;
    m += n * n;
    R->LUr = m;
    m += n * n;
    R->LUcr = m;
    m += n * n;
    R->LUci = m;
    m += n * n;
    R->Z = m;
    m += 3 * n;
    R->W = m;
    m += 3 * n;
    R->F = m;
    m += 3 * n;
    R->Q = m;
    R->pr = piv;
    R->pc = piv + n;
    R->S = S;
    R->sys_ref = args[0];
    Py_INCREF(args[0]);
    R->n = n;
    R->t = t0;
    R->t_bound = t0;
    /* scipy's validate_tol raises rtol below 100 eps to 100 eps */
    R->rtol = rtol < 100.0 * R_EPS ? 100.0 * R_EPS : rtol;
    R->h_abs = first;
    double nt = 10.0 * R_EPS / R->rtol, st = sqrt(R->rtol);
    st = st < 0.03 ? st : 0.03;
    R->newton_tol = nt > st ? nt : st;
    R->mu_real = 3.0 + pow(3.0, 2.0 / 3.0) - pow(3.0, 1.0 / 3.0);
    R->mu_re = 3.0 + 0.5 * (pow(3.0, 1.0 / 3.0) - pow(3.0, 2.0 / 3.0));
    R->mu_im = -0.5 * (pow(3.0, 5.0 / 6.0) + pow(3.0, 7.0 / 6.0));
    for (int j = 0; j < n; j++) {
        R->y[j] = y0[j];
        R->atol[j] = atol[j];
    }
    PyObject *cap = PyCapsule_New(R, RADAU, radau_free);
    if (!cap) {
        Py_DECREF(args[0]);
        free(mem);
        free(piv);
        free(R);
    }
    return cap;
}

/* radau_advance(solver, t_bound, u0, u1, u2, u3, y_address, max_steps)
 *   -> (code, t, last step size): the held commands u, then steps to t_bound (code 0), or
 *   the failure (1: step size below 10 ulp of t, 2: non-finite state or derivative, 3: more
 *   than max_steps steps) at t; the state at t is copied to y_address. Interruptible: the
 *   signal handlers run every 1000 steps (a KeyboardInterrupt comes through). */
static PyObject *py_radau_advance(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (!nargs_is(nargs, 8, "radau_advance"))
        return NULL;
    Radau *R = PyCapsule_GetPointer(args[0], RADAU);
    double in[5];
    if (!R || get_doubles(args + 1, 5, in) < 0)
        return NULL;
    double *out = PyLong_AsVoidPtr(args[6]);
    long max_steps = PyLong_AsLong(args[7]);
    if (PyErr_Occurred())
        return NULL;
    for (int i = 0; i < 4; i++)
        R->S->u[i] = in[1 + i];
    int code = r_begin(R, in[0]);
    for (long done = 0; code == RD_OK || code == RD_BUDGET;) {
        long chunk = max_steps - done < 1000 ? max_steps - done : 1000;
        code = r_run(R, chunk);
        if (code != RD_BUDGET)
            break;
        done += chunk;
        if (done >= max_steps) {
            code = RD_TOO_MANY;
            break;
        }
        if (PyErr_CheckSignals() < 0)
            return NULL;
    }
    for (int j = 0; j < R->n; j++)
        out[j] = R->y[j];
    double res[2] = {R->t, R->step_size};
    PyObject *t = float_tuple(res, 2, 1, 0);
    if (!t)
        return NULL;
    PyObject *c = PyLong_FromLong(code);
    if (!c) {
        Py_DECREF(t);
        return NULL;
    }
    PyTuple_SetItem(t, 0, c);   /* steals c, releases the placeholder */
    return t;
}

/* radau_stats(solver) -> (nfev, njev, nlu, nstep, nreject, h_abs) */
static PyObject *py_radau_stats(PyObject *self, PyObject *solver)
{
    (void)self;
    Radau *R = PyCapsule_GetPointer(solver, RADAU);
    if (!R)
        return NULL;
    double v[6] = {(double)R->nfev, (double)R->njev, (double)R->nlu, (double)R->nstep,
                   (double)R->nreject, R->h_abs};
    return float_tuple(v, 6, 0, 0);
}

static PyObject *py_abi(PyObject *self, PyObject *unused)
{
    (void)self;
    (void)unused;
    return PyLong_FromLong(BH_ABI);
}

static PyMethodDef METHODS[] = {
    {"abi_version", py_abi, METH_NOARGS, "version of the kernels' interface"},
    {"block", py_block, METH_O, "a parameter block (capsule) holding a sequence of floats"},
    {"drive_step", (PyCFunction)(void (*)(void))py_drive_step, METH_FASTCALL,
     "ValveCylinder._step in C"},
    {"drive_derivatives_into", (PyCFunction)(void (*)(void))py_drive_derivatives_into,
     METH_FASTCALL, "ValveCylinder.derivatives_and_outputs in C, on buffers"},
    {"pump_step", (PyCFunction)(void (*)(void))py_pump_step, METH_FASTCALL,
     "PowerUnit._step in C"},
    {"arm_step", (PyCFunction)(void (*)(void))py_arm_step, METH_FASTCALL,
     "Arm.step_unchecked in C"},
    {"arm_outputs", (PyCFunction)(void (*)(void))py_arm_outputs, METH_FASTCALL,
     "Arm.outputs in C"},
    {"arm_holding", (PyCFunction)(void (*)(void))py_arm_holding, METH_FASTCALL,
     "Arm.holding_forces in C"},
    {"tool_into", (PyCFunction)(void (*)(void))py_tool_into, METH_FASTCALL,
     "tool_kernel in C, on a buffer"},
    {"arm_accel_into", (PyCFunction)(void (*)(void))py_arm_accel_into, METH_FASTCALL,
     "accel_kernel in C, on buffers"},
    {"system", (PyCFunction)(void (*)(void))py_system, METH_FASTCALL,
     "the reference's right-hand side (a capsule)"},
    {"system_set_u", (PyCFunction)(void (*)(void))py_system_set_u, METH_FASTCALL,
     "the held valve commands of a system"},
    {"system_rhs_into", (PyCFunction)(void (*)(void))py_system_rhs_into, METH_FASTCALL,
     "ReferenceSimulation.rhs in C, on buffers"},
    {"radau", (PyCFunction)(void (*)(void))py_radau, METH_FASTCALL,
     "a Radau IIA (order 5) solver of a system, as scipy.integrate.Radau"},
    {"radau_advance", (PyCFunction)(void (*)(void))py_radau_advance, METH_FASTCALL,
     "continue a Radau solver to t_bound with new held commands"},
    {"radau_stats", py_radau_stats, METH_O, "counters of a Radau solver"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef MODULE = {
    PyModuleDef_HEAD_INIT, "_bhkernels",
    "Compiled drive and arm kernels of backhoe-cosim (components/native.py).", -1, METHODS,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__bhkernels(void) { return PyModule_Create(&MODULE); }
