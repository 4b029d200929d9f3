# Types of mechanics.py for its compiled form (Cython's augmenting declarations): no logic
# here, the arithmetic is the .py's. C's math functions stand for Python's math module.
cimport cython
from libc cimport math


cdef class ArmConstants:
    cdef public double k1, c1, psi1, k2, c2, psi2, a1, a4
    cdef public double h2k, h2c, h3off, fok, foc, p31k, p31c, p32k, p32c, th4off
    cdef public double dmin[4]
    cdef public double m1, m2, m3, m4, u1, w1, cm2, cm3x, cm3y, I1, I23, I4, g
    cdef public double cx[3]
    cdef public double cy[3]
    cdef public double fb[4]
    cdef public double ffc[4]
    cdef public double ffs[4]
    cdef public double fic1[4]
    cdef public double fic2[4]
    cdef public double slo[4]
    cdef public double shi[4]
    cdef public double sk[4]
    cdef public double sc[4]
    cdef public double sramp[4]
    cdef public double vlo[4]
    cdef public double vhi[4]
    cdef public double gamma


cdef class Terms:
    cdef public double jm[10]
    cdef public double fr[9]
    cdef public double jb[32]
    cdef public double ab[8]
    cdef public double yb[4]
    cdef public double ang[6]
    cdef public double jt[8]
    cdef public double M[16]
    cdef public double h[4]
    cdef public double G[4]


cdef class ArmWork:
    cdef public double x[4]
    cdef public double v[4]
    cdef public double f[4]
    cdef public double fx, fy
    cdef public double out[16]
    cdef public double acc[4]
    cdef public double xn[4]
    cdef public double vn[4]
    cdef public double x2[4]
    cdef public double v2[4]
    cdef public int on[4]
    cdef public int e2[4]
    cdef public int en[4]
    cdef public double r[4]
    cdef public double bd[4]
    cdef public double kd[4]
    cdef public double r2[4]
    cdef public double bd2[4]
    cdef public double kd2[4]
    cdef public double W[16]
    cdef public double L[10]
    cdef public double L2[10]
    cdef public double b[4]
    cdef public double kv1[4]
    cdef public double kx1[4]
    cdef public double a2[4]
    cdef public double d[4]
    cdef public double rx2[4]
    cdef public double kv2[4]
    cdef public Terms T
    cdef public Terms T2
    cdef public int out_ok


@cython.locals(u=double, s=double)
cdef (double, double, double) acos_map(double k, double c, double psi, double d)

@cython.locals(s=double)
cdef (double, double, double) acos_jet(double u0, double u1, double u2)

@cython.locals(f=double, f1=double)
cdef (double, double, double) div_jet(double a0, double a1, double a2, double b0, double b1,
                                      double b2)

@cython.locals(h20=double, h21=double, h22=double, cs=double, sn=double, q0=double, q1=double,
               q2=double, r0=double, r1=double, r2=double, j0=double, j1=double, j2=double,
               p310=double, p311=double, p312=double, p320=double, p321=double, p322=double)
cdef (double, double, double) bucket_jet(ArmConstants c, double d)

@cython.locals(jm='double*')
cpdef void joint_maps(ArmConstants c, double x0, double x1, double x2, double x3,
                      Terms T) except *

@cython.locals(jm='double*', p2=double, p4=double, fr='double*')
cdef void link_frames(Terms T, double v0, double v1, double v3) noexcept

@cython.locals(fr='double*', c1=double, s1=double, c2=double, s2=double, c4=double,
               s4=double, w1=double, w2=double, w4=double, d3=double, a1=double, a4=double)
cpdef (double, double, double, double) tool_from_maps(ArmConstants c, Terms T, double v0,
                                                      double v1, double v2, double v3)

cpdef (double, double, double, double) tool(ArmConstants c, double x0, double x1, double x2,
                                            double x3, double v0, double v1, double v2,
                                            double v3, Terms T)

@cython.locals(jm='double*', fr='double*', t1=double, t2=double, d3=double, t4=double,
               c1=double, s1=double, c2=double, s2=double, c4=double, s4=double, w1=double,
               w2=double, w4=double, ab1=double, ab2=double, ab4=double, w1s=double,
               w2s=double, w4s=double, a1=double, a4=double, jb='double*', ab='double*',
               yb='double*', ang='double*', i=int, o1x=double, o1y=double, o1ax=double,
               o1ay=double, u=double, w=double, P1x=double, P1y=double, ae=double, an=double,
               k=double, P2x=double, P2y=double, q2x=double, q2y=double, o3ax=double,
               o3ay=double, o3y=double, cx=double, cy=double, cxp=double, cyp=double,
               cxpp=double, cypp=double, P4x=double, P4y=double, L4x=double, L4y=double,
               vv=double, jt='double*')
cpdef void bodies(ArmConstants c, double x0, double x1, double x2, double x3, double v0,
                  double v1, double v2, double v3, Terms T) except *

@cython.locals(jb='double*', ab='double*', t1=double, t2=double, t4=double, ab1=double,
               ab2=double, ab4=double, a0x=double, a0y=double, b0x=double, b0y=double,
               b1x=double, b1y=double, c0x=double, c0y=double, c1x=double, c1y=double,
               c2x=double, c2y=double, d0x=double, d0y=double, d1x=double, d1y=double,
               d2x=double, d2y=double, d3x=double, d3y=double, e1x=double, e1y=double,
               e2x=double, e2y=double, e3x=double, e3y=double, e4x=double, e4y=double,
               m1=double, m2=double, m3=double, m4=double, I1=double, I23=double, I4=double,
               I234=double, g=double, M00=double, M01=double, M02=double, M03=double,
               M11=double, M12=double, M13=double, M22=double, M23=double, M33=double,
               i4a=double, i234a=double, h='double*', G='double*', M='double*')
cpdef void terms(ArmConstants c, double x0, double x1, double x2, double x3, double v0,
                 double v1, double v2, double v3, Terms T) except *

@cython.locals(yb='double*')
cpdef double potential(ArmConstants c, double x0, double x1, double x2, double x3,
                       Terms T) except? -1.0

@cython.locals(z=double, th=double, sech2=double, ex=double, level=double, slope=double)
cpdef (double, double) friction(double B, double fc, double fs, double ic1, double ic2,
                                double v)

@cython.locals(p=double, ce=double, f=double)
cpdef (double, double, double) end_stop(double x, double v, double lo, double hi, double k,
                                        double cc, double ramp)

@cython.locals(i=int, xi=double, vi=double, ff=double, slope=double, lo=double, hi=double,
               k=double, cc=double, fes=double, ke=double, ce=double)
cdef void forces(ArmConstants c, double *x, double *v, double *f, double fx, double fy,
                 int *on, Terms T, double *r, double *bd, double *kd) except *

@cython.locals(a00=double, l10=double, l20=double, l30=double, a11=double, l21=double,
               l31=double, a22=double, l32=double, a33=double)
cdef void chol(double *A, double *L) except *

@cython.locals(a00=double, l10=double, l20=double, l30=double, a11=double, l21=double,
               l31=double, a22=double, l32=double, a33=double, y0=double, y1=double,
               y2=double, y3=double, z1=double, z2=double, z3=double)
cdef void chol_solve(double *L, double *b, double *z) except *

@cython.locals(T=Terms, i=int)
cpdef void accel(ArmConstants c, ArmWork w) except *

cpdef (double, double, double, double) arm_tool(ArmConstants c, const double[::1] y,
                                                Py_ssize_t ix, Terms T)

@cython.locals(i=Py_ssize_t)
cpdef void arm_rates(ArmConstants c, ArmWork w, const double[::1] y, Py_ssize_t ix,
                     double[::1] dy) except *

@cython.locals(T=Terms, i=int)
cpdef void holding(ArmConstants c, ArmWork w) except *

@cython.locals(i=int)
cdef void engaged(ArmConstants c, double *x, int *on) noexcept

@cython.locals(gh=double, x='double*', v='double*', T=Terms, M='double*', W='double*',
               bd='double*', kd='double*', kv1='double*', kx1='double*', x2='double*',
               v2='double*', rx2='double*', kv2='double*', b='double*', T2=Terms,
               d='double*', i=int)
cdef void ros2_pass(ArmConstants c, ArmWork w, double h) except *

@cython.locals(on='int*', _it=int, same=int, i=int, need=int)
cdef void ros2_step(ArmConstants c, ArmWork w, double h) except *

@cython.locals(T=Terms, out='double*', i=int)
cpdef void outputs(ArmConstants c, ArmWork w) except *

@cython.locals(x0=double, x1=double, x2=double, x3=double, v0=double, v1=double, v2=double,
               v3=double, _s=int, i=int, finite=int)
cpdef int arm_step(ArmConstants c, ArmWork w, double hs, int n) except -1


cdef class ArmStepper:
    cdef public ArmConstants c
    cdef public ArmWork w
    cdef public double[::1] values
    cdef public int[::1] inputs, outputs, reads
    cdef public long read_count
    cdef public double max_substep, plan_h, hs
    cdef public int n
    cdef public double step_in, h, t
    cdef public long steps

    @cython.locals(values='double[::1]', inputs='int[::1]', outputs='int[::1]',
                   i=Py_ssize_t, n=int, w=ArmWork, x0=double, x1=double, x2=double, x3=double, v0=double,
                   v1=double, v2=double, v3=double, bad=int)
    cpdef int step(self, double t, double h) except -1

    @cython.locals(values='double[::1]', w=ArmWork, reads='int[::1]', i=Py_ssize_t)
    cpdef int read(self) except -1


cdef class LoadConstants:
    cdef public int kind
    cdef public double g, density, length, ground_y, mass, k, c, L0, y_rest, ground_k, cg
    cdef public double ground_ramp, max_substep


cdef class LoadState:
    cdef public double y, v, y_bad, v_bad, f_mean_x, f_mean_y


@cython.locals(lifted=double)
cpdef double chain_force(LoadConstants c, double tool_y)

@cython.locals(s=double, t=double)
cpdef double pallet_tension(LoadConstants c, double tool_y, double tool_vy, double y, double v)

@cython.locals(pen=double, cd=double, n=double)
cpdef double pallet_ground(LoadConstants c, double y, double v)

cpdef double pallet_accel(LoadConstants c, double tool_y, double tool_vy, double y, double v)

cpdef double load_force_y(LoadConstants c, LoadState st, double tool_y, double tool_vy)

@cython.locals(n=int, hs=double, y=double, v=double, i=int, t=double, y1=double, y2=double,
               y3=double, a1=double, a2=double, a3=double, a4=double, b1=double, b2=double,
               b3=double, b4=double)
cpdef int load_advance(LoadConstants c, LoadState st, double h, double ty,
                       double tvy) except -1

@cython.locals(y=double, v=double, f0=double, f1=double, f_mean_y=double)
cpdef int load_step_mean(LoadConstants c, LoadState st, double h, double tx, double ty,
                         double tvx, double tvy) except -1


cdef class LoadStepper:
    cdef public LoadConstants c
    cdef public LoadState st
    cdef public double[::1] values
    cdef public int[::1] inputs, outputs, reads
    cdef public long read_count
    cdef public double step_in, h, t
    cdef public long steps

    @cython.locals(values='double[::1]', inputs='int[::1]', st=LoadState)
    cpdef int step(self, double t, double h) except -1

    @cython.locals(values='double[::1]')
    cpdef int read(self) except -1


@cython.locals(tool=(double, double, double, double), pallet=bint)
cpdef void rig_arm_rates(ArmConstants c, ArmWork w, LoadConstants lc, LoadState st, Terms T,
                         const double[::1] y, Py_ssize_t ix, Py_ssize_t il,
                         double[::1] dy) except *
