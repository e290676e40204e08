"""Simulation Level of Detail: clusters of particles stepped as single bodies.

:class:`SLODParams` holds the limits; :class:`ClusterIndex` is the physically
based hybrid subdivision (sparse uniform grid over mass bins, cells
subdivided as kd-trees) that keeps every alive particle in exactly one
cluster; :class:`SLODLayer` is the step that :class:`slodpy.Simulation`
runs when ``slod=`` is given. See ``docs/slod.md``.
"""

from slodpy.slod.auto import AutoSLOD
from slodpy.slod.controller import FrameRateController, response_metrics
from slodpy.slod.error_budget import ErrorBudgetController
from slodpy.slod.index import Cell, ClusterIndex
from slodpy.slod.layer import SLODLayer
from slodpy.slod.params import SLODParams
from slodpy.slod.regions import (
    BACKGROUND,
    LOG_COLUMNS,
    Box,
    Region,
    RegionSet,
    Shape,
    Sphere,
    full_detail,
)

__all__ = [
    "AutoSLOD",
    "BACKGROUND",
    "LOG_COLUMNS",
    "Box",
    "Cell",
    "ClusterIndex",
    "ErrorBudgetController",
    "FrameRateController",
    "Region",
    "RegionSet",
    "SLODLayer",
    "SLODParams",
    "Shape",
    "Sphere",
    "full_detail",
    "response_metrics",
]
