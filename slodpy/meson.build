py.install_sources(
  [
    '__init__.py',
    '__main__.py',
    '_validate.py',
    'baselines.py',
    'camera.py',
    'cli.py',
    'colliders.py',
    'demo.py',
    'emitters.py',
    'figures.py',
    'forces.py',
    'integrate.py',
    'log.py',
    'metrics.py',
    'nbody.py',
    'particles.py',
    'reproduce.py',
    'scenes.py',
    'simulation.py',
    'sweep.py',
  ],
  subdir: 'slodpy',
)

py.install_sources(
  [
    'slod/__init__.py',
    'slod/auto.py',
    'slod/controller.py',
    'slod/error_budget.py',
    'slod/index.py',
    'slod/layer.py',
    'slod/params.py',
    'slod/regions.py',
  ],
  subdir: 'slodpy/slod',
)

subdir('_core')
