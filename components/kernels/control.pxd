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
