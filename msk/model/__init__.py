"""Robot model layer: descriptions, skeleton (Pinocchio), quaternions, actuators, springs, friction, paths."""

from msk.model.robot import Anchor, JointRange, Muscle, Robot, Wrap, load_robot
from msk.model.skeleton import Joint, Skeleton


def __getattr__(name: str):  # lazy: path kernels compile with numba on first use
    if name in ("MusclePaths", "check_paths"):
        from msk.model import path

        return getattr(path, name)
    raise AttributeError(name)


__all__ = ["Anchor", "Joint", "JointRange", "Muscle", "MusclePaths", "Robot", "Skeleton", "Wrap", "check_paths",
           "load_robot"]
