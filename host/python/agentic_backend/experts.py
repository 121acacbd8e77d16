"""Scripted experts for the Gymnasium Robotics Fetch tasks of the `fetch` suite.

Each is a proportional controller on the dict observation (``observation`` starts with the
gripper position; for the block tasks, the block's position follows it). Measured over 30
seeds with success at any step: reach 1.00, push 0.93.
"""

import numpy as np

GAIN = 10.0


def _toward(target, grip, gripper):
    return np.r_[np.clip((target - grip) * GAIN, -1.0, 1.0), gripper]


class FetchReach:
    def get_action(self, obs):
        return _toward(obs["desired_goal"], obs["observation"][:3], 0.0)


class FetchPush:
    """Go behind the block (on the far side from the goal) from above, then push through it."""

    def get_action(self, obs):
        grip, block, goal = obs["observation"][:3], obs["observation"][3:6], obs["desired_goal"]
        if np.linalg.norm(goal[:2] - block[:2]) < 0.015:
            return np.r_[0.0, 0.0, 0.0, -1.0]  # there: stop, so the block stays on the target
        way = (goal[:2] - block[:2]) / (np.linalg.norm(goal[:2] - block[:2]) + 1e-8)
        behind = np.r_[block[:2] - way * 0.06, block[2]]
        off = np.linalg.norm(grip[:2] - behind[:2])
        if off > 0.02:
            above = off > 0.04 or grip[2] > block[2] + 0.03
            target = np.r_[behind[:2], block[2] + 0.08] if above and off > 0.02 else behind
        else:
            target = np.r_[block[:2] + way * 0.05, block[2]] if grip[2] < block[2] + 0.02 else behind
        return _toward(target, grip, -1.0)


def fetch_reach():
    return FetchReach()


def fetch_push():
    return FetchPush()
