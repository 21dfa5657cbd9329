"""The ``robocasa365-atomic-seen`` suite: 18 tasks × 50 scenes (paper §3.1, Table 4, App. C)."""

from __future__ import annotations

from importlib import resources

from pydantic import Field

from mail_robosuite.suites import DataSuite

__all__ = ["RoboCasaSuite"]


class RoboCasaSuite(DataSuite):
    """RoboCasa365 Atomic-Seen: 18 tasks × 50 scenes, PandaOmron at 20 Hz (paper §3.1)."""

    DATA_FILE = resources.files("mail_robocasa") / "data" / "robocasa365-atomic-seen.yaml"

    class Config(DataSuite.Config):
        fast_render: bool = Field(False, description="image-sized buffer, no MSAA/shadows/"
                                  "reflections (off: 256² at full quality, as pi0.5 and GR00T "
                                  "were trained)")

    def env_class(self):
        from .env import RoboCasaEnv

        return RoboCasaEnv

    def freezer(self):
        from .env import Freezer

        return Freezer(self.data)
