py.install_sources(['__init__.py'], subdir: 'slodpy/_core')

# _cluster.pyx includes the _cluster_*.pxi rooms and its _cluster.pxd, _nbody.pyx its
# _nbody_*.pxi rooms: Cython's depfile tells ninja, so an edit to any of them rebuilds
# the module (no list to keep here)
foreach ext : ['_info', '_kernels', '_fields', '_cluster', '_nbody', '_rides',
               '_bumper', '_grass', '_queue']
  py.extension_module(
    ext,
    ext + '.pyx',
    cython_args: cython_args,
    # _fields: its AVX-512 kernels must not fuse a * b + c (AVX-512F has FMA), so that
    # every level gives the portable code's bits
    c_args: ext == '_fields' ? c_args + ['-ffp-contract=off'] : c_args,
    dependencies: [omp],
    install: true,
    subdir: 'slodpy/_core',
  )
endforeach
