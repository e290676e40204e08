py.install_sources(['__init__.py'], subdir: 'slodpy/_core')

foreach ext : ['_info', '_kernels', '_fields', '_cluster', '_nbody', '_rides',
               '_bumper', '_grass']
  py.extension_module(
    ext,
    ext + '.pyx',
    cython_args: cython_args,
    c_args: c_args,
    dependencies: [omp],
    install: true,
    subdir: 'slodpy/_core',
  )
endforeach
