"""slodpy: Simulation Level of Detail for particle systems.

After O'Brien, Fisher & Lin, *Automatic Simplification of Particle System
Dynamics* (Computer Animation 2001): particles are grouped into clusters by a
physically based hybrid subdivision, the dynamics engine steps only the
clusters' centres of mass, and every member follows its cluster.
"""

from slodpy.colliders import Collider, Plane
from slodpy.forces import Drag, Force, Gravity
from slodpy.integrate import Engine
from slodpy.log import Recorder, read_log
from slodpy.particles import ParticleSet
from slodpy.simulation import CostModelClock, Simulation

__version__ = "0.1.0"

__all__ = [
    "Collider",
    "CostModelClock",
    "Drag",
    "Engine",
    "Force",
    "Gravity",
    "ParticleSet",
    "Plane",
    "Recorder",
    "Simulation",
    "__version__",
    "read_log",
]
