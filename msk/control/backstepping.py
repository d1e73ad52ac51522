"""Backstepping (thesis Section 6.1): the DSC structure without its filters; phi_1 on the host, phi_2 and
phi_3 on the ECUs with the controller derivatives set to zero, as in the thesis' own implementation
(Section 6.1.4)."""

from __future__ import annotations

from msk.control.dsc import DynamicSurfaceControl


class Backstepping(DynamicSurfaceControl):
    """Backstepping of Section 6.1 (Eq. 6.21, 6.32, 6.38 with phi_1_dot = phi_2_dot = 0)."""

    name = "backstepping"
    description = "backstepping (Section 6.1)"
    filtered = False  # options: msk.control.options.BacksteppingOptions (derivatives estimated by default)
