"""Any LeRobot ``PreTrainedPolicy`` as a MAIL SDK policy (registered policy ``lerobot``).

``mail_lerobot.policy.LeRobotPolicy`` runs where lerobot is installed (its own environment,
``bash adapters/lerobot/setup.sh``); the harness reaches it through ``mail serve lerobot``.
This module imports nothing.
"""

__version__ = "0.1.0"
