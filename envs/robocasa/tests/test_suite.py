"""The RoboCasa365 Atomic-Seen suite against the paper (Table 4, Appendix C, §3.1)."""

from __future__ import annotations

import importlib.util

import pytest

from mail_robocasa.suite import RoboCasaSuite
from mail_robosuite.suites import load_suite_data
from mail_sdk.types import Role

# The paper's Table 4 (tab:suite): the 18 Atomic-Seen tasks and their horizons (20 Hz).
PAPER_HORIZONS = {
    "CloseBlenderLid": 900, "PickPlaceCounterToStove": 600, "CloseFridge": 900,
    "PickPlaceDrawerToCounter": 750, "CloseToasterOvenDoor": 450, "PickPlaceSinkToCounter": 900,
    "CoffeeSetupMug": 600, "PickPlaceToasterToCounter": 600, "NavigateKitchen": 450,
    "SlideDishwasherRack": 450, "OpenCabinet": 1050, "TurnOffStove": 750, "OpenDrawer": 750,
    "TurnOnElectricKettle": 450, "OpenStandMixerHead": 450, "TurnOnMicrowave": 450,
    "PickPlaceCounterToCabinet": 750, "TurnOnSinkFaucet": 600,
}
# Appendix C (app:mail-tables): 5 pick-and-place, 6 small-appliance, 7 fixture/navigation tasks.
PAPER_CATEGORIES = {
    "pick-and-place": {"PickPlaceCounterToCabinet", "PickPlaceCounterToStove",
                       "PickPlaceDrawerToCounter", "PickPlaceSinkToCounter",
                       "PickPlaceToasterToCounter"},
    "small appliances": {"CloseBlenderLid", "CoffeeSetupMug", "OpenStandMixerHead",
                         "SlideDishwasherRack", "TurnOnElectricKettle", "TurnOnMicrowave"},
    "fixtures and navigation": {"CloseFridge", "CloseToasterOvenDoor", "NavigateKitchen",
                                "OpenCabinet", "OpenDrawer", "TurnOffStove", "TurnOnSinkFaucet"},
}


def test_robocasa_suite_matches_the_paper():
    d = load_suite_data("robocasa365-atomic-seen")
    assert {t.name: t.horizon for t in d.tasks} == PAPER_HORIZONS
    by_cat: dict[str, set] = {}
    for t in d.tasks:
        by_cat.setdefault(t.category, set()).add(t.name)
    assert by_cat == PAPER_CATEGORIES
    # §3.1: 50 fixed scenes per task, 900 in all; PandaOmron at 20 Hz; RoboCasa365 1.0.1 (App. A)
    assert d.n_bench == 50 and d.n_bench * len(d.tasks) == 900
    assert d.robot == "PandaOmron" and d.control_hz == 20
    assert d.requires == {"robocasa": "1.0.1"}
    assert d.per_scene_model and d.backend == "robocasa"
    for t in d.tasks:  # DESIGN.md: RoboCasa's camera → role map
        assert t.cameras == {"robot0_agentview_left": Role.THIRD_PERSON,
                             "robot0_agentview_right": Role.THIRD_PERSON,
                             "robot0_eye_in_hand": Role.WRIST}


def test_registered_through_the_plugin_path(manager):
    from mail_sdk import make_suite

    assert isinstance(make_suite("robocasa365-atomic-seen"), RoboCasaSuite)
    assert manager.get("suites", "robocasa365-atomic-seen").distribution == "mail-robocasa"
    assert manager.get("envs", "robocasa").distribution == "mail-robocasa"


@pytest.mark.skipif(importlib.util.find_spec("robocasa") is not None,
                    reason="robocasa is installed here")
def test_robocasa_missing_says_what_to_install():
    with pytest.raises(RuntimeError, match=r"runs on RoboCasa, which is not installed here: "
                       r"build RoboCasa365 1\.0\.1's environment with `bash envs/robocasa/"
                       r"setup\.sh`.*ROBOCASA_ASSETS_PATH"):
        RoboCasaSuite().make_env("OpenDrawer")


def test_renders_as_the_backbones_were_trained():
    # robocasa's gym wrapper (PandaOmronKeyConverter.get_camera_config) renders 256² images,
    # at robosuite's full quality; pi0.5 and GR00T were trained on those.
    s = RoboCasaSuite()
    assert s.data.image_size == 256 and s.config.fast_render is False
    assert {(t.height, t.width) for task in s.tasks for t in task.cameras} == {(256, 256)}
    assert RoboCasaSuite(fast_render=True).config.fast_render is True
