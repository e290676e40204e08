"""View-dependent culling of dynamic systems (Chenney & Forsyth, I3D 1997).

Systems out of the viewer's sight are not simulated; when one comes back into
view it gets a state a viewer could expect from its last observation:
integrated forward within the predictability horizon, sampled from the
system's long-run state distribution beyond it, or given by the phase
schedule (decay energy model, stationary rest).
"""

from slodpy.culling.tiltawhirl import PHASES, Schedule, TiltAWhirl, TiltParams

__all__ = ["PHASES", "Schedule", "TiltAWhirl", "TiltParams"]
