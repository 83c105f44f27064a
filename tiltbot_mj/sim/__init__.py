"""Running the robot: scenarios (TOML), the closed-loop rollout in either engine, the log and
its outputs (files, plots, video).

Layer above the physics (:mod:`~tiltbot_mj.control`, :mod:`~tiltbot_mj.hybrid`) and the
motions; the studies and the applications build on it.
"""
