"""Compiled kernels of slodpy (Cython).

Everything in here trusts its inputs: shapes, dtypes and finiteness are
checked by the Python layer that calls it (see ``slodpy/_validate.py``).
"""
