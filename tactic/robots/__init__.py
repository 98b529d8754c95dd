"""Robot descriptions, taxel layouts and batched kinematics."""

from tactic.robots.robot import ROBOTS, Robot, TaxelLayout, load_robot

__all__ = ["ROBOTS", "Robot", "TaxelLayout", "load_robot"]
