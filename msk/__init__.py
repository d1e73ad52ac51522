"""msk: from identification to deployment of musculoskeletal robots.

    from msk import load_robot
    robot = load_robot("anthrob")
"""

from msk.errors import MskError
from msk.model.robot import load_robot

__version__ = "0.1.0"
__all__ = ["MskError", "load_robot", "__version__"]
