project(
  'slodpy', 'c', 'cython',
  version: '0.1.0',
  meson_version: '>=1.1.0',
  default_options: ['buildtype=release', 'b_ndebug=if-release', 'c_std=c11'],
)

py = import('python').find_installation(pure: false)
omp = dependency('openmp', required: false)

# Global Cython directives, set once here (as scikit-learn does).
cython_args = [
  '-X', 'language_level=3',
  '-X', 'boundscheck=False',
  '-X', 'wraparound=False',
  '-X', 'cdivision=True',
  '-X', 'initializedcheck=False',
  '-X', 'nonecheck=False',
]
c_args = ['-DNPY_NO_DEPRECATED_API=NPY_1_9_API_VERSION']
if omp.found()
  c_args += ['-DSLODPY_HAVE_OPENMP=1']
endif

subdir('slodpy')
