py.install_sources(
  [
    '__init__.py',
    '__main__.py',
    '_validate.py',
    'baselines.py',
    'camera.py',
    'checkpoint.py',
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
    'resumable.py',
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

py.install_sources(
  [
    'culling/__init__.py',
    'culling/_bench.py',
    'culling/_progress.py',
    'culling/bumper.py',
    'culling/cli.py',
    'culling/distribution.py',
    'culling/figures.py',
    'culling/lyapunov.py',
    'culling/park.py',
    'culling/plausibility.py',
    'culling/reentry.py',
    'culling/report.py',
    'culling/tiltawhirl.py',
  ],
  subdir: 'slodpy/culling',
)

py.install_sources(
  [
    'prairie/__init__.py',
    'prairie/blade.py',
    'prairie/cli.py',
    'prairie/experiments.py',
    'prairie/figures.py',
    'prairie/field.py',
    'prairie/posture.py',
    'prairie/preview.py',
    'prairie/scene.py',
    'prairie/wind.py',
  ],
  subdir: 'slodpy/prairie',
)

subdir('_core')
