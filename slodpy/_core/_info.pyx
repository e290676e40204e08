# cython: language_level=3
"""Build and threading facts: whether OpenMP is compiled in, and thread counts."""

cdef extern from *:
    """
    #ifdef _OPENMP
    #include <omp.h>
    static int slodpy_openmp_enabled(void) { return 1; }
    static int slodpy_max_threads(void) { return omp_get_max_threads(); }
    static int slodpy_openmp_version(void) { return _OPENMP; }
    #else
    static int slodpy_openmp_enabled(void) { return 0; }
    static int slodpy_max_threads(void) { return 1; }
    static int slodpy_openmp_version(void) { return 0; }
    #endif
    """
    int slodpy_openmp_enabled()
    int slodpy_max_threads()
    int slodpy_openmp_version()


def openmp_enabled():
    """Return True if the compiled core was built with OpenMP."""
    return bool(slodpy_openmp_enabled())


def max_threads():
    """Return the number of threads OpenMP would use by default (1 without OpenMP)."""
    return int(slodpy_max_threads())


def openmp_version():
    """Return the ``_OPENMP`` date macro (e.g. 201511), or 0 without OpenMP."""
    return int(slodpy_openmp_version())
