"""Generated examples, so that the main jobs run with no data files.

``surfaces``: example meshes and analytic surfaces (carpet-like sheet, hemispherical
cap, saddle, quarter-torus strip).  ``boxes``: six-face deformed boxes for solids.  ``handles``:
plates with holes of any genus, closed or open (:func:`holed_plate`).
"""

from .surfaces import *  # noqa: F401,F403
from .surfaces import __all__ as _surfaces_all
from .boxes import *  # noqa: F401,F403
from .boxes import __all__ as _boxes_all
from .handles import holed_plate  # noqa: F401

__all__ = list(_surfaces_all) + list(_boxes_all) + ["holed_plate"]
