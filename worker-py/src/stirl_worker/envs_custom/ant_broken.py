"""Broken-leg Ant (docs/algorithms.md §9.2): Gymnasium's Ant-v5 with some legs' actuators at gear 0.

A broken leg's hip and ankle motors get gear 0 after the model is built, so they produce no
torque and the leg is dead weight; everything else (model, observation with 105 dims by default,
8-dim action, reward, termination) is Ant-v5's. The ctrl cost still counts the broken legs'
actions, as in Ant-v5.

Which leg is which, from the body positions in Gymnasium's ant.xml. Ant-v5 rewards velocity
along +x, so +x is forward and +y is left:

| leg N (joints hip_N, ankle_N) | xml body        | hip position  | leg here    |
|-------------------------------|-----------------|---------------|-------------|
| 1                             | front_left_leg  | (+0.2, +0.2)  | front-left  |
| 2                             | front_right_leg | (-0.2, +0.2)  | back-left   |
| 3                             | back_leg        | (-0.2, -0.2)  | back-right  |
| 4                             | right_back_leg  | (+0.2, -0.2)  | front-right |

(The xml's body names do not match the +x-forward geometry for legs 2 and 4; positions decide.)
Ant-v5's actuator order is hip_4, ankle_4, hip_1, ankle_1, hip_2, ankle_2, hip_3, ankle_3, so
actuators are found by their joint names, not by index.
"""

from __future__ import annotations

from gymnasium import utils
from gymnasium.envs.mujoco.ant_v5 import AntEnv

LEG_NAMES = {1: "front-left", 2: "back-left", 3: "back-right", 4: "front-right"}


def leg_joint_names(leg: int) -> tuple[str, str]:
    if leg not in LEG_NAMES:
        raise ValueError(f"Ant legs are numbered 1-4, not {leg!r}")
    return (f"hip_{leg}", f"ankle_{leg}")


class BrokenAntEnv(AntEnv):
    """Ant-v5 whose `broken_legs` (numbers as in the table above) have no torque."""

    def __init__(self, broken_legs: tuple[int, ...] = (3,), **kwargs) -> None:
        broken_legs = tuple(sorted({int(leg) for leg in broken_legs}))
        super().__init__(**kwargs)
        # AntEnv's own EzPickle call does not know broken_legs; record the full arguments.
        utils.EzPickle.__init__(self, broken_legs=broken_legs, **kwargs)
        self.broken_legs = broken_legs
        self.broken_joints = tuple(j for leg in broken_legs for j in leg_joint_names(leg))
        self.broken_actuators = tuple(self._actuator_for(j) for j in self.broken_joints)
        for i in self.broken_actuators:
            self.model.actuator_gear[i, 0] = 0.0

    def _actuator_for(self, joint_name: str) -> int:
        joint_id = self.model.joint(joint_name).id
        for i in range(self.model.nu):
            if self.model.actuator_trnid[i, 0] == joint_id:
                return i
        raise ValueError(f"no actuator drives joint {joint_name!r}")
