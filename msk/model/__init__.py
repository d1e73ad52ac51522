"""Robot model layer: descriptions, skeleton (Pinocchio), quaternions, actuators, springs, friction, paths."""

from msk.model.robot import Anchor, JointRange, Muscle, Robot, Wrap, load_robot
from msk.model.skeleton import Joint, Skeleton

__all__ = ["Anchor", "Joint", "JointRange", "Muscle", "Robot", "Skeleton", "Wrap", "load_robot"]
