"""Prairies in real time (Perbet & Cani, I3D 2001): grass with three levels of detail.

* :mod:`~slodpy.prairie.wind`: the wind primitives (``Breeze``, ``Gust``,
  ``Whirlwind``, ``Blast``), vector fields ``w(x, t)`` composable by sum and
  :class:`slodpy.forces.Force` objects too;
* :mod:`~slodpy.prairie.blade`: the near level's quadratic Bezier blade
  (Jahrmann & Wimmer 2017) in Cython, with its NumPy twin;
* :mod:`~slodpy.prairie.posture`: the medium level's posture table (HDF5) and
  damped posture index;
* :mod:`~slodpy.prairie.field`: patches, quality presets, culling, levels,
  transitions and the :class:`Frame` a renderer draws;
* :mod:`~slodpy.prairie.scene`, :mod:`~slodpy.prairie.preview`,
  :mod:`~slodpy.prairie.cli`, :mod:`~slodpy.prairie.figures`: a ready scene,
  matplotlib previews and GIFs, ``slodpy run prairie``, figures from logs.
"""

from slodpy.prairie.blade import BladeParams
from slodpy.prairie.field import QUALITIES, Frame, Prairie, Quality
from slodpy.prairie.posture import PostureTable
from slodpy.prairie.wind import Blast, Breeze, Calm, Gust, Whirlwind, WindField, WindSum, make_wind

__all__ = ["BladeParams", "Blast", "Breeze", "Calm", "Frame", "Gust", "PostureTable", "Prairie",
           "QUALITIES", "Quality", "Whirlwind", "WindField", "WindSum", "make_wind"]
