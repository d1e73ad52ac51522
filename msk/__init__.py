"""msk: from identification to deployment of musculoskeletal robots.

    from msk import load_robot
    robot = load_robot("anthrob")
"""

import os as _os
from pathlib import Path as _Path

# numba caches compiled kernels next to the sources; in a read-only install use a per-user cache instead.
if "NUMBA_CACHE_DIR" not in _os.environ and not _os.access(_Path(__file__).parent, _os.W_OK):
    _os.environ["NUMBA_CACHE_DIR"] = str(_Path.home() / ".cache" / "msk" / "numba")

from msk.core.errors import MskError  # noqa: E402
from msk.model.robot import load_robot  # noqa: E402

#: The version of msk, written only here (pyproject.toml reads it: dynamic = ["version"]).
__version__ = "0.1.0"
__all__ = ["MskError", "load_robot", "__version__"]
