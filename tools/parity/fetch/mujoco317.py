"""Gymnasium-Robotics 1.4.2 on MuJoCo 3.17: the one workaround every script that builds a Fetch
task needs, imported for its effect (`import mujoco317`) before the first `gym.make`.

The bindings' `mjtJoint` members are now enum objects whose `__eq__` does not accept the
`numpy.int32` in `model.jnt_type`, so `joint_type in (mjtJoint.mjJNT_HINGE,
mjtJoint.mjJNT_SLIDE)` (tuple membership compares `member == value`) is False and
`mujoco_utils.set_joint_qpos` fails its assertion while `_env_setup` sets the initial slide
joints. (`value == member`, with numpy on the left, still works.) `mujoco_utils` gets a proxy of
the `mujoco` module whose `mjtJoint` holds plain ints; everything else is delegated unchanged,
so the simulation is untouched. The Gymnasium-Robotics environments are registered here too.
"""

import gymnasium as gym
import gymnasium_robotics
import mujoco
from gymnasium_robotics.utils import mujoco_utils


class _JointTypes:
    mjJNT_FREE = int(mujoco.mjtJoint.mjJNT_FREE)
    mjJNT_BALL = int(mujoco.mjtJoint.mjJNT_BALL)
    mjJNT_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)
    mjJNT_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)


class _MujocoProxy:
    mjtJoint = _JointTypes

    def __getattr__(self, name):
        return getattr(mujoco, name)


mujoco_utils.mujoco = _MujocoProxy()
gym.register_envs(gymnasium_robotics)
