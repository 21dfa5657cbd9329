"""The suites as data: the embedded suite's shape, suite discovery through the registry."""

from __future__ import annotations

import pytest

from mail_sdk.protocols import Suite
from mail_robosuite.suites import (
    DataSuite, EmbeddedSuite, UnknownNameError, load_suite_data, scene_seed, suite_names,
)
from mail_sdk.types import Role

def test_data_suites_are_found_through_the_registry():
    # mail-robocasa's suite is a DataSuite of another distribution, found like a third party's.
    libero = {"libero", "libero-spatial", "libero-object", "libero-goal", "libero-10", "libero-90"}
    assert set(suite_names()) == {"embedded", "embedded-long", "robocasa365-atomic-seen", *libero}


def test_embedded_suite_shape():
    d = load_suite_data("embedded")
    assert len(d.tasks) >= 4 and d.robot == "Panda" and d.image_size == 128
    assert d.n_bench >= 20 and d.n_train > 0
    for t in d.tasks:
        roles = list(t.cameras.values())
        assert roles.count(Role.THIRD_PERSON) == 2 and roles.count(Role.WRIST) == 1, t.name
        assert "robot0_eye_in_hand" in t.cameras
        assert t.category in d.categories and t.horizon > 1 and t.expert
    assert d.task("PickPlaceCan").cameras.keys() >= {"agentview", "frontview"}  # no sideview
    # Lift's cube: widened from robosuite's ±0.03 m so the task needs vision
    assert d.task("Lift").placement["ObjectSampler"].x_range == (-0.12, 0.12)


def test_bench_and_train_seeds_are_disjoint():
    for name in suite_names():
        d = load_suite_data(name)
        for t in d.tasks:
            bench = {scene_seed(d.name, t.name, "bench", i) for i in range(d.n_bench)}
            train = {scene_seed(d.name, t.name, "train", i) for i in range(d.n_train)}
            assert len(bench) == d.n_bench and len(train) == d.n_train
            assert not bench & train


def test_suite_objects_satisfy_the_protocol(embedded):
    assert isinstance(embedded, Suite)
    assert [t.name for t in embedded.tasks] == ["Lift", "Stack", "PickPlaceCan", "Door"]
    scenes = embedded.scenes("Door", "train")
    assert len(scenes) == embedded.data.n_train
    assert scenes[3].key == "Door/train/0003" and scenes[3].seed == scene_seed(
        "embedded", "Door", "train", 3)
    info = embedded.suite_info()
    assert info["Lift"] == {"n_scenes": 25, "category": "pick", "horizon": 150}


def test_registered_through_the_plugin_path(manager):
    from mail_sdk import make_suite

    assert isinstance(make_suite("embedded"), EmbeddedSuite)
    assert isinstance(make_suite("robocasa365-atomic-seen"), DataSuite)
    assert manager.get("suites", "embedded").distribution == "mail-robosuite"
    assert "robosuite" in manager.registry("envs")
    assert {"scripted-expert", "blind-expert"} <= set(manager.registry("policies"))


def test_unknown_names_list_the_valid_ones(embedded):
    with pytest.raises(UnknownNameError, match=r"unknown suite 'embeded'.*Did you mean "
                       r"'embedded'.*robocasa365-atomic-seen"):
        load_suite_data("embeded")
    with pytest.raises(UnknownNameError, match=r"unknown task 'lift'.*Did you mean 'Lift'.*"
                       r"Valid tasks: Lift, Stack, PickPlaceCan, Door"):
        embedded.scenes("lift")
    with pytest.raises(UnknownNameError, match=r"unknown split 'test'.*bench, train"):
        embedded.scenes("Lift", "test")


def test_scene_hash_covers_only_what_shapes_a_scene():
    d = load_suite_data("embedded")
    t0 = d.tasks[0]
    relabel = d.model_copy(update={"tasks": (t0.model_copy(update={"horizon": 999}),
                                             *d.tasks[1:])})
    assert relabel.sha256() == d.sha256()  # a horizon does not change any frozen state
    moved = d.model_copy(update={"settle_steps": d.settle_steps + 1})
    assert moved.sha256() != d.sha256()


def test_bad_suite_file_names_the_field(tmp_path):
    from mail_robosuite.suites import read_suite_file

    p = tmp_path / "bad.yaml"
    p.write_text("name: x\nbackend: robosuite\nrobot: Panda\nn_bench: 0\nn_train: 1\n"
                 "tasks: []\n")
    with pytest.raises(ValueError, match=r"bad.yaml: n_bench: Input should be greater than 0"):
        read_suite_file(p)


def test_a_broken_suite_plugin_is_named_not_unknown(bare_manager):
    from mail_sdk.hookspecs import hookimpl
    from mail_sdk.plugins import PluginError

    class Broken:
        @hookimpl
        def register_suites(self, register):
            register("broken-data", "no_such_module_xyz:Suite")

    bare_manager.register(Broken(), name="broken")
    with pytest.raises(PluginError, match=r"suite 'broken-data' \(plugin 'broken'.*cannot import"):
        load_suite_data("broken-data")
