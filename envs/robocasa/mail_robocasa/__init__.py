"""mail-robocasa: the RoboCasa365 Atomic-Seen suite of MAIL-Bench (paper §3.1).

RoboCasa pins its own numpy and mujoco, so this plugin lives in its own environment beside
robocasa (docs/robocasa365.md). Importing it imports neither robocasa nor MuJoCo.
"""
