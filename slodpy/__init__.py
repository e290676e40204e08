"""slodpy: Simulation Level of Detail for particle systems.

After O'Brien, Fisher & Lin, *Automatic Simplification of Particle System
Dynamics* (Computer Animation 2001): particles are grouped into clusters by a
physically based hybrid subdivision, the dynamics engine steps only the
clusters' centres of mass, and every member follows its cluster.
"""

from slodpy import baselines, figures, metrics, nbody, scenes, slod
from slodpy.camera import Camera, CameraPath
from slodpy.checkpoint import load
from slodpy.colliders import Collider, Cone, HeightField, Plane, Sphere
from slodpy.emitters import BoxEmitter, ConeEmitter, DiskEmitter, Emitter, PointEmitter
from slodpy.forces import Attractor, Buoyancy, Drag, Force, Gravity, Turbulence, Vortex, Wind
from slodpy.integrate import INTEGRATORS, Engine
from slodpy.log import Recorder, read_log
from slodpy.nbody import NBodyGravity
from slodpy.particles import ParticleSet
from slodpy.simulation import CostModelClock, Simulation
from slodpy.slod import FrameRateController, Region, RegionSet, SLODParams
from slodpy.sweep import sweep

__version__ = "0.1.0"

__all__ = [
    "Attractor",
    "BoxEmitter",
    "Buoyancy",
    "Camera",
    "CameraPath",
    "Collider",
    "Cone",
    "ConeEmitter",
    "CostModelClock",
    "DiskEmitter",
    "Drag",
    "Emitter",
    "Engine",
    "Force",
    "FrameRateController",
    "Gravity",
    "HeightField",
    "INTEGRATORS",
    "NBodyGravity",
    "ParticleSet",
    "Plane",
    "PointEmitter",
    "Recorder",
    "Region",
    "RegionSet",
    "SLODParams",
    "Simulation",
    "Sphere",
    "Turbulence",
    "Vortex",
    "Wind",
    "__version__",
    "load",
    "baselines",
    "figures",
    "metrics",
    "nbody",
    "read_log",
    "scenes",
    "slod",
    "sweep",
]
