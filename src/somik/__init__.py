"""somik: inverse kinematics of a robot arm by a Kohonen self-organising map.

The computation layers (``robot``, ``path``, ``schedule``, ``som``, ``readout``, ``dynamics``,
``tracking``) are plain numpy/numba and never import viser; ``somik.app`` is the only package that
does. Data flows one way: config -> robot/path -> som -> readout -> tracking -> app.
"""

from somik.errors import ConfigError, ScheduleError, SomikError, UrdfError

__version__ = "0.1.0"

__all__ = ["ConfigError", "ScheduleError", "SomikError", "UrdfError", "__version__"]
