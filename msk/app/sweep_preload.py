"""Imported once by the forkserver of ``msk sweep``'s local cluster (:func:`msk.app.sweep.start_cluster`):
the modules a run needs, so that every worker forked from it starts with them loaded instead of importing
them again (seconds per worker on a busy machine)."""

from __future__ import annotations

import msk.app.backends  # noqa: F401
import msk.app.run  # noqa: F401
import msk.app.sweep  # noqa: F401
import msk.control.controller  # noqa: F401
import msk.control.trajectory  # noqa: F401
import msk.io.control_toml  # noqa: F401
import msk.model.path  # noqa: F401
import msk.model.robot  # noqa: F401
import msk.report.metrics  # noqa: F401
import msk.sim.backend  # noqa: F401
