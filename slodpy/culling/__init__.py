"""View-dependent culling of dynamic systems (Chenney & Forsyth, I3D 1997).

Systems out of the viewer's sight are not simulated; when one comes back into
view it gets a state a viewer could expect from its last observation:
integrated forward while the viewer could still predict it, sampled from the
system's long-run state distribution beyond that, or given by the phase
schedule (precomputed start and stop, decay energy model, stationary rest).

Modules: :mod:`~slodpy.culling.tiltawhirl` (equations, schedule, compiled
integrator), :mod:`~slodpy.culling.lyapunov` (exponent, horizon),
:mod:`~slodpy.culling.distribution` (P_i, HDF5), :mod:`~slodpy.culling.reentry`
(the re-entry model), :mod:`~slodpy.culling.plausibility` (samples against an
ensemble of full runs, mixing time), :mod:`~slodpy.culling.park` (the scene and
its four culling modes), :mod:`~slodpy.culling.figures`, :mod:`~slodpy.culling.cli`.
"""

from slodpy.culling.distribution import StateDistribution, build_distribution
from slodpy.culling.lyapunov import horizon, largest_lyapunov
from slodpy.culling.park import MODES, Park, culling_model
from slodpy.culling.reentry import ReentryModel
from slodpy.culling.tiltawhirl import PHASES, Schedule, TiltAWhirl, TiltParams

__all__ = ["MODES", "PHASES", "Park", "ReentryModel", "Schedule", "StateDistribution",
           "TiltAWhirl", "TiltParams", "build_distribution", "culling_model", "horizon",
           "largest_lyapunov"]
