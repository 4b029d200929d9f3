# Types of hydraulics.py for its compiled form (Cython's augmenting declarations): no logic
# here, the arithmetic is the .py's. C's math functions stand for Python's math module.
cimport cython
from libc cimport math


cdef class FluidConstants:
    cdef public double a, inv_bf, inv_c, c, p0, pmin


@cython.locals(pa=double, eps=double)
cpdef double bulk_modulus(FluidConstants f, double p) except? -1.0

@cython.locals(pa=double)
cpdef double air_fraction(FluidConstants f, double p) except? -1.0

@cython.locals(r=double)
cpdef double signed_sqrt(double dp, double p_tr) except? -1.0

@cython.locals(adp=double, r=double)
cpdef double signed_sqrt_slope(double dp, double p_tr) except? -1.0

cpdef double opening(double x_v, double dead_band)


cdef class DriveConstants:
    cdef public double ka, kb, ptr, db, aa, ab, cl, g, prel, pac, pmin, pmax, va0, vb0, vmin
    cdef public FluidConstants fluid
    cdef public bint three
    cdef public int ix
    cdef public double a[9]
    cdef public double b[3]


cdef class SpoolStep:
    cdef public int n
    cdef public double hs
    cdef public double ad[9]
    cdef public double bd[3]


@cython.locals(ad='double*', bd='double*', hs=double, ix=int, ka=double, kb=double, ptr=double, aa=double, ab=double,
               g=double, prel=double, pac=double, pmin=double, pmax=double,
               fl=FluidConstants, vol_s=double, vol_t=double, vol_c=double, impulse=double,
               f_old=double, k=int, uk=double, xv_old=double, n0=double, n1=double,
               n2=double, o=double, xm=double, va=double, vb=double, qa=double, da=double,
               qb=double, db_=double, ra=double, rb=double, ga=double, gb=double,
               leak=double, ca=double, cb=double, dpa=double, dpb=double, pa_new=double,
               pb_new=double, lim=double, f_new=double, bad=int)
cpdef tuple drive_step(DriveConstants c, SpoolStep d, double s0, double s1, double s2,
                       double p_a, double p_b, double u, object us, double p_s, double x,
                       double v)

cdef class DriveState:
    cdef public double delay, s0, s1, s2, p_a, p_b, time, u0
    cdef public list hist_t, hist_u
    cdef public Py_ssize_t head
    cdef public double force, force_mean, q_s, q_t, x_v, vol_c, plan_h, p_a_bad, p_b_bad
    cdef public SpoolStep plan


@cython.locals(ht=list, td=double, k=Py_ssize_t, end=Py_ssize_t)
cpdef double drive_delayed(DriveState st, double t) except? -1.0

@cython.locals(ht=list, k=Py_ssize_t, td_last=double, us=list, j=int)
cpdef object drive_commands(DriveState st, double t0, double hs, int n, double first)

@cython.locals(d=SpoolStep, us=object, pushed=int, bad=int, vol_s=double, vol_t=double,
               vol_c=double, impulse=double, s0=double, s1=double, s2=double, p_a=double,
               p_b=double, xv=double, force=double, force_mean=double, q_s=double,
               q_t=double)
cpdef int drive_advance(DriveConstants c, DriveState st, double u, double p_s, double x,
                        double v, double h, double t0) except -1


cdef class DriveStepper:
    cdef public DriveConstants c
    cdef public DriveState st
    cdef public double[::1] values
    cdef public int[::1] inputs, outputs
    cdef public object grid
    cdef public double step_in, h, t
    cdef public long steps

    @cython.locals(st=DriveState, values='double[::1]', inputs='int[::1]',
                   outputs='int[::1]', u=double, bad=int)
    cpdef int step(self, double t, double h) except -1


cpdef (double, double) port_flows(double ka, double kb, double ptr, double o, double p_s,
                                  double p_a, double p_b)

cpdef (double, double) port_flow_slopes(double ka, double kb, double ptr, double o,
                                        double p_s, double p_a, double p_b)

cpdef (double, double) check_valves(double p, double g, double prel, double pac)

@cython.locals(a='double*', b='double*', s0=double, s1=double, s2=double, ip=Py_ssize_t, p_a=double, p_b=double,
               o=double, qa=double, qb=double, g=double, ra=double, rb=double, va=double,
               vb=double, leak=double)
cpdef tuple drive_rates(DriveConstants c, const double[::1] y, Py_ssize_t i0, double u, double p_s,
                        double x, double v, double[::1] dy)


cdef class PumpConstants:
    cdef public double kp, ki, pcmd, cl, g, prel, pmax, qmax, vc
    cdef public FluidConstants fluid
    cdef public double w, zeta


cdef class SwashStep:
    cdef public int n
    cdef public double hs, a00, a01, a10, a11, b0, b1


cpdef (double, double) relief(double p, double g, double prel)

@cython.locals(hs=double, kp=double, ki=double, pcmd=double, cl=double, g=double,
               prel=double, pmax=double, vol_pump=double, e=double, u=double, windup=bint,
               al_old=double, al_new=double, am=double, q_p=double, rel=double, grel=double,
               cc=double, dps=double, bad=int, _k=int)
cpdef tuple pump_step(PumpConstants c, SwashStep d, double ps, double al, double ad_, double z,
                      double q_load)

cdef class PumpState:
    cdef public double p_s, alpha, alpha_dot, z, q_pump, swash, plan_h, p_s_bad, alpha_bad
    cdef public SwashStep plan


@cython.locals(bad=int, ps=double, al=double, ad_=double, z=double, vol_pump=double,
               q_pump=double)
cpdef int pump_advance(PumpConstants c, PumpState st, double q_load, double h) except -1


cdef class PumpStepper:
    cdef public PumpConstants c
    cdef public PumpState st
    cdef public double[::1] values
    cdef public int[::1] inputs, outputs
    cdef public Py_ssize_t i_pcmd
    cdef public double step_in, h, t
    cdef public long steps

    @cython.locals(st=PumpState, values='double[::1]', inputs='int[::1]',
                   outputs='int[::1]', q_load=double, bad=int)
    cpdef int step(self, double t, double h) except -1


@cython.locals(ps=double, al=double, ad_=double, z=double, e=double, u_raw=double, u=double,
               am=double, q_p=double, rel=double, dz=double, w=double)
cpdef void pump_rates(PumpConstants c, const double[::1] y, Py_ssize_t i0, double q_load,
                      double[::1] dy) except *


cdef class RigHydraulics:
    cdef public PumpConstants pump
    cdef public list drives
    cdef public Py_ssize_t offsets[4]
    cdef public Py_ssize_t ix
    cdef public double u[4]
    cdef public double f[4]


@cython.locals(p_s=double, ix=Py_ssize_t, q_s=double, i=Py_ssize_t, f=double, q=double)
cpdef void rig_rates(RigHydraulics r, const double[::1] y, double[::1] dy) except *
