"""The LIBERO suites as :class:`~mail_robosuite.suites.DataSuite` s over ``data/<suite>.yaml``.

``libero-spatial``, ``libero-object``, ``libero-goal``, ``libero-10`` (each its own category),
``libero`` (those four suites' 40 tasks; the categories of its scoring tables are the four
suites) and ``libero-90``. Every task's 50 bench scenes are its 50 official initial states, in
order; there is no train split (LIBERO's demonstrations are the training data).
"""

from __future__ import annotations

from importlib import resources

from pydantic import Field

from mail_robosuite.suites import DataSuite

__all__ = ["LiberoSuite", "SUITES"]


class LiberoSuite(DataSuite):
    """One LIBERO suite; subclasses name the data file (one class per registered name)."""

    NAME = "libero-spatial"

    class Config(DataSuite.Config):
        fast_render: bool = Field(False, description="image-sized buffer, no MSAA/shadows/"
                                  "reflections (default off: the pixels LIBERO policies were "
                                  "trained on)")

    @classmethod
    def read_data(cls):
        cls.DATA_FILE = resources.files("mail_libero") / "data" / f"{cls.NAME}.yaml"
        return super().read_data()

    def env_class(self):
        from .env import LiberoEnv

        return LiberoEnv

    def freezer(self):
        from .env import LiberoFreezer

        return LiberoFreezer(self.data)


class LiberoSpatialSuite(LiberoSuite):
    NAME = "libero-spatial"


class LiberoObjectSuite(LiberoSuite):
    NAME = "libero-object"


class LiberoGoalSuite(LiberoSuite):
    NAME = "libero-goal"


class Libero10Suite(LiberoSuite):
    NAME = "libero-10"


class Libero90Suite(LiberoSuite):
    NAME = "libero-90"


class LiberoFourSuite(LiberoSuite):
    NAME = "libero"


SUITES = {c.NAME: c for c in (LiberoSpatialSuite, LiberoObjectSuite, LiberoGoalSuite,
                              Libero10Suite, LiberoFourSuite, Libero90Suite)}
"""Every LIBERO suite by its registered name."""
