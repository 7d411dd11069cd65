"""``steadyaim.ahrs``, the public name of :mod:`steadyaim.estimation.ahrs` (IMU orientation).

The same objects under the same ``__all__``, not copies.
"""

from steadyaim.estimation.ahrs import *  # noqa: F403
from steadyaim.estimation.ahrs import __all__  # noqa: F401
