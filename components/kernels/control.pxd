# Types of control.py for its compiled form (Cython's augmenting declarations): no logic
# here, the arithmetic is the .py's. C's math functions stand for Python's math module.
cimport cython
from libc cimport math


cdef class ProfileTable:
    cdef public Py_ssize_t n
    cdef public double[::1] t0, coef
    cdef public double t_start, duration, x_first, x_last


@cython.locals(t0='double[::1]', c='double[::1]', lo=Py_ssize_t, hi=Py_ssize_t,
               mid=Py_ssize_t, i=Py_ssize_t, k=Py_ssize_t, c0=double, c1=double, c2=double,
               c3=double, c4=double, c5=double, tau=double, x=double, v=double, a=double,
               j=double)
cpdef (double, double, double, double) profile_at(ProfileTable p, double t)


cdef class ProfileStepper:
    cdef public ProfileTable p
    cdef public double[::1] values
    cdef public int[::1] outputs
    cdef public object grid
    cdef public double step_in, h, t
    cdef public long steps

    @cython.locals(te=double, x=double, v=double, a=double, j=double, values='double[::1]',
                   outputs='int[::1]')
    cpdef int step(self, double t, double h) except -1



cdef class ControlConstants:
    cdef public int law, n, lambda_on
    cdef public bint filter_law
    cdef public double T, resolution, u_max, deadband, kp_hold, area_ratio, kp, ki, khp
    cdef public double tau_hp, kffp, kffn, alpha, lam, k, sign_tol


cdef class ControlState:
    cdef public long next, count
    cdef public bint held, p_l_seen
    cdef public double[::1] x_hold, u, buf, avg
    cdef public int n_buf, n_avg
    cdef public double e_prev, u_pi, u_hp, p_l_prev, u_smc, s_v, s_a


cpdef double quantise(double x, double resolution)

cpdef double saturate(double u, double u_max)

cpdef double deadband_compensate(double u, double band)

cpdef double sign_of(double x, double tol)

@cython.locals(s_e=double, w=double)
cpdef double smc_rate(ControlConstants c, ControlState st, double e)

@cython.locals(n=int, e=double, buf='double[::1]', avg='double[::1]', i=int, m=int,
               total=double)
cpdef double smc_dipper(ControlConstants c, ControlState st, double x_ref, double x_q)

@cython.locals(half_t=double, e=double, u_pi=double, p_l_prev=double, u_hp=double,
               u_ff=double)
cpdef double vff_dipper(ControlConstants c, ControlState st, double x_ref, double v_ref,
                        double x_q, double p_l)

@cython.locals(res=double, q0=double, q1=double, q2=double, q3=double, hold='double[::1]',
               u_max=double, u='double[::1]', d=double)
cpdef void control_sample(ControlConstants c, ControlState st, double x_ref, double v_ref,
                          double x0, double x1, double x2, double x3, double p_a,
                          double p_b) except *

@cython.locals(ts=double, taken=int)
cpdef int control_until(ControlConstants c, ControlState st, double end, double x_ref,
                        double v_ref, double x0, double x1, double x2, double x3, double p_a,
                        double p_b) except -1


cdef class ControllerStepper:
    cdef public ControlConstants c
    cdef public ControlState st
    cdef public double[::1] values
    cdef public int[::1] inputs, outputs
    cdef public object grid
    cdef public double step_in, h, t
    cdef public long steps

    @cython.locals(end=double, values='double[::1]', inputs='int[::1]', outputs='int[::1]',
                   st=ControlState, u='double[::1]')
    cpdef int step(self, double t, double h) except -1
