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

@cython.locals(ps=double, al=double, ad_=double, z=double, e=double, u_raw=double, u=double,
               am=double, q_p=double, rel=double, dz=double, w=double)
cpdef void pump_rates(PumpConstants c, const double[::1] y, Py_ssize_t i0, double q_load,
                      double[::1] dy) except *
