"""The arm: Pinocchio model, end-effector frame, task axes, and the terms of one state.

``Robot`` (:mod:`.model`) loads a URDF and evaluates M, C, G, J, J̇; ``TaskTerms``
(:mod:`.task_space`) holds them with the operational-space terms; ``KNOWN_ROBOTS``
(:mod:`.catalogue`) names the arms of example-robot-data; :mod:`.urdf_check` checks a URDF
before Pinocchio reads it.
"""

from udetask.robot.catalogue import KNOWN_ROBOTS, KnownRobot, example_robot_data_dir
from udetask.robot.model import AXES, Robot, find_frame
from udetask.robot.task_space import TaskTerms

__all__ = ["AXES", "KNOWN_ROBOTS", "KnownRobot", "Robot", "TaskTerms",
           "example_robot_data_dir", "find_frame"]
