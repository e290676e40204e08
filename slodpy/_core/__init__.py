"""Compiled kernels of slodpy (Cython).

One module per concern: ``_kernels`` (integrators, plane and height-field
colliders), ``_fields`` (curl noise), ``_nbody`` (direct and Barnes-Hut
gravity; its rooms ``_nbody_direct.pxi``, ``_nbody_tree.pxi`` and
``_nbody_walk.pxi``), ``_rides`` and ``_bumper`` (culling's rides), ``_grass`` (prairie
blades), ``_info`` (OpenMP), and ``_cluster``, SLOD's hybrid subdivision,
whose one class is split into rooms: ``_cluster.pxd`` (its fields) and the
``_cluster_*.pxi`` files it includes (cells, kdtree, pool, merge, step,
maintain, inspect, state; each file says what it holds and keeps).

Everything in here trusts its inputs: shapes, dtypes and finiteness are
checked by the Python layer that calls it (see ``slodpy/_validate.py``).
"""
