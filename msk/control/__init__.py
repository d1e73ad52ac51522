"""Low-level (ECU) and high-level control: force-controller design, gains files, step responses, ..."""

from msk.control.force_design import ForceDesign, PoleSpec, build_force_design, solve_force_design
from msk.control.gains import GainSet, MuscleGains, default_gains, load_gains

__all__ = ["ForceDesign", "GainSet", "MuscleGains", "PoleSpec", "build_force_design", "default_gains",
           "load_gains", "solve_force_design"]
