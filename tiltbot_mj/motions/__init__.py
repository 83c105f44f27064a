"""Motions: the stepover's key poses (:mod:`~tiltbot_mj.motions.stepover`) and the walking
gait (:mod:`~tiltbot_mj.motions.gait`), as cosine-blended joint trajectories."""

from tiltbot_mj.motions.stepover import (
    H_FOOT,
    L_FOOT,
    L_LINK,
    M_FOOT,
    M_LINK,
    M_TOTAL,
    Pose,
    balanced_scaling,
    dynamic_stepover_poses,
    dynamic_stepover_table,
    landing_time,
    pose,
    standing_pose,
    stepover_poses,
    swap,
    tilt_alternations,
    to_toml,
)

__all__ = [
    "H_FOOT",
    "L_FOOT",
    "L_LINK",
    "M_FOOT",
    "M_LINK",
    "M_TOTAL",
    "Pose",
    "balanced_scaling",
    "dynamic_stepover_poses",
    "dynamic_stepover_table",
    "landing_time",
    "pose",
    "standing_pose",
    "stepover_poses",
    "swap",
    "tilt_alternations",
    "to_toml",
]
