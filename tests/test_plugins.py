"""Plugin discovery and registries (DESIGN.md "Plugins"): a fresh manager per test."""

import importlib.metadata as md
import os
import subprocess
import sys
import textwrap

import pytest
from pydantic import BaseModel, ConfigDict

from mail_sdk import plugins
from mail_sdk.hookspecs import hookimpl
from mail_sdk.plugins import PluginError, PluginManager


class Cfg(BaseModel):
    model_config = ConfigDict(extra="forbid")
    gain: float = 1.0


class Thing:
    Config = Cfg

    def __init__(self, config):
        self.config = config

    def start(self, lost, history, env):
        pass

    def predict(self, observation, executed):
        pass


class InlinePlugin:
    @hookimpl
    def register_predictors(self, register):
        register("flowish", Thing, description="a thing")
        register("lazy-thing", "tests_lazy_target:Target")


def test_inline_plugin_registers_and_config_is_validated(bare_manager):
    bare_manager.register(InlinePlugin(), name="inline")
    obj = plugins.make_predictor("flowish", gain=2.5)
    assert isinstance(obj, Thing) and obj.config.gain == 2.5
    with pytest.raises(PluginError, match=r"predictor 'flowish' \(plugin 'inline'\): invalid "
                                          r"config: gian: unknown field"):
        plugins.make_predictor("flowish", gian=1.0)
    with pytest.raises(PluginError, match="gain: Input should be a valid number"):
        plugins.make_predictor("flowish", gain="fast")


def test_make_checks_what_it_built_against_the_protocol(bare_manager):
    """Gymnasium's lesson: make never returns an arbitrary object, and says whose it is."""
    class Half:  # a predictor without predict()
        def start(self, lost, history, env):
            pass

    class Raises:
        def __init__(self):
            raise OSError("no such checkpoint /x.pt")

    class NoSpec:  # spec of the wrong type
        spec = {"cameras": []}

        def reset(self, seed, instruction):
            pass

        def act(self, observation):
            pass

    class P:
        @hookimpl
        def register_predictors(self, register):
            register("half", Half)

        @hookimpl
        def register_policies(self, register):
            register("raises", Raises)
            register("no-spec", NoSpec)

    bare_manager.register(P(), name="contract")
    with pytest.raises(PluginError, match=r"^predictor 'half' \(plugin 'contract'\): built a "
                                          r"Half, which is not a Predictor: it lacks predict$"):
        plugins.make_predictor("half")
    with pytest.raises(PluginError, match=r"^policy 'raises' \(plugin 'contract'\): constructor "
                                          r"raised OSError: no such checkpoint /x\.pt$"):
        plugins.make_policy("raises")
    with pytest.raises(PluginError, match=r"policy 'no-spec' .*declares spec of type dict, not "
                                          r"PolicySpec"):
        plugins.make_policy("no-spec")


def test_unknown_name_did_you_mean(bare_manager):
    bare_manager.register(InlinePlugin(), name="inline")
    with pytest.raises(PluginError, match=r"unknown predictor 'flowsh'\. Did you mean 'flowish'\? "
                                          r"Known predictors: flowish, lazy-thing"):
        plugins.make_predictor("flowsh")


def test_lazy_factory_imported_only_by_make(bare_manager, tmp_path, monkeypatch):
    (tmp_path / "tests_lazy_target.py").write_text(textwrap.dedent("""
        class Target:
            def __init__(self, **kw):
                self.kw = kw

            def start(self, lost, history, env):
                pass

            def predict(self, observation, executed):
                pass
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    bare_manager.register(InlinePlugin(), name="inline")
    assert "tests_lazy_target" not in sys.modules
    assert "lazy-thing" in bare_manager.registry("predictors")
    assert "tests_lazy_target" not in sys.modules  # listing does not import
    assert plugins.make_predictor("lazy-thing", a=1).kw == {"a": 1}
    sys.modules.pop("tests_lazy_target", None)


def test_lazy_factory_import_error_names_plugin(bare_manager):
    class Broken:
        @hookimpl
        def register_gates(self, register):
            register("ghost", "no_such_module_xyz:Gate")

    bare_manager.register(Broken(), name="broken-gates")
    with pytest.raises(PluginError, match=r"gate 'ghost' \(plugin 'broken-gates'.*cannot import "
                                          r"'no_such_module_xyz:Gate'.*ModuleNotFoundError"):
        plugins.make_gate("ghost")


def test_duplicate_registration_names_both_plugins(bare_manager):
    class A:
        @hookimpl
        def register_gates(self, register):
            register("g", Thing)

    class B(A):
        pass

    bare_manager.register(A(), name="first")
    bare_manager.register(B(), name="second")
    with pytest.raises(PluginError, match="'g' is registered by both plugin 'first' and plugin "
                                          "'second'"):
        bare_manager.registry("gates")


def _fake_eps(monkeypatch, tmp_path, names_values):
    """Real EntryPoint objects whose targets are real modules written to tmp_path."""
    eps = [md.EntryPoint(name=n, value=v, group="mail_sdk") for n, v in names_values]
    monkeypatch.setattr(plugins.md, "entry_points", lambda group: eps)
    monkeypatch.syspath_prepend(str(tmp_path))


def test_plugin_that_raises_on_import_is_reported_and_others_load(monkeypatch, tmp_path):
    (tmp_path / "good_mail_plugin.py").write_text(textwrap.dedent("""
        from mail_sdk.hookspecs import hookimpl
        @hookimpl
        def register_gates(register):
            register("fine", dict)
    """))
    (tmp_path / "bad_mail_plugin.py").write_text("raise RuntimeError('boom at import')\n")
    _fake_eps(monkeypatch, tmp_path, [("bad", "bad_mail_plugin"), ("good", "good_mail_plugin")])
    m = PluginManager()
    with pytest.warns(UserWarning, match="plugin 'bad'.*failed to load: RuntimeError: boom"):
        names = set(m.registry("gates"))
    assert names == {"fine"}
    assert [(f.plugin, f.error) for f in m.failures] == [("bad", "RuntimeError: boom at import")]
    with pytest.raises(PluginError, match="plugin 'bad'.*failed to load"):
        m.get("gates", "missing")


def test_allowlist_and_autoload_switch(monkeypatch, tmp_path):
    for n in ("p_one", "p_two"):
        (tmp_path / f"{n}.py").write_text(textwrap.dedent(f"""
            from mail_sdk.hookspecs import hookimpl
            @hookimpl
            def register_gates(register):
                register("{n}", dict)
        """))
    _fake_eps(monkeypatch, tmp_path, [("one", "p_one"), ("two", "p_two")])
    monkeypatch.setenv("MAIL_PLUGINS", "two")
    assert set(PluginManager.from_environ().registry("gates")) == {"p_two"}
    monkeypatch.delenv("MAIL_PLUGINS")
    monkeypatch.setenv("MAIL_DISABLE_PLUGIN_AUTOLOAD", "1")
    assert set(PluginManager.from_environ().registry("gates")) == set()
    monkeypatch.setenv("MAIL_PLUGINS", "one")
    assert set(PluginManager.from_environ().registry("gates")) == {"p_one"}
    monkeypatch.delenv("MAIL_DISABLE_PLUGIN_AUTOLOAD")
    monkeypatch.delenv("MAIL_PLUGINS")
    assert set(PluginManager.from_environ().registry("gates")) == {"p_one", "p_two"}


def test_an_allowlist_that_hides_a_plugin_is_named_in_the_error():
    out = subprocess.run([sys.executable, "-m", "mail_sdk.cli", "check", "policy", "hold-still"],
                         capture_output=True, text=True, env={**os.environ,
                                                              "MAIL_PLUGINS": "garbage"})
    assert out.returncode == 1
    assert "unknown policy 'hold-still'" in out.stdout
    assert ("(MAIL_PLUGINS='garbage' loads only the plugins it names; no installed plugin is "
            "named 'garbage'; installed plugins: ") in out.stdout
    assert "thirdparty_fixture" in out.stdout  # where hold-still would come from


def test_real_entry_point_discovery_of_installed_distributions(manager):
    """The first-party plugin distributions and the third-party fixture, found by entry point.

    The core registers nothing itself: every plugin comes from its own distribution."""
    versions = manager.versions()
    dists = {v["distribution"] for v in versions.values()}
    assert {"mail-robosuite", "mail-robocasa", "mail-reference", "mail-openpi", "mail-groot",
            "mail-flow", "mail-persistworld", "mail-gates", "mail-thirdparty-fixture"} <= dists
    assert "mail-sdk" not in dists
    assert versions["thirdparty_fixture"]["version"] == "0.0.1"
    assert manager.registry("policies")["hold-still"].distribution == "mail-thirdparty-fixture"
    assert manager.failures == []


def test_import_loads_no_plugin_and_no_torch():
    code = ("import sys, mail_sdk; heavy = [m for m in sys.modules if m.split('.')[0] in "
            "('torch', 'robosuite', 'mujoco', 'cv2', 'ray', 'mail_openpi', 'mail_groot', "
            "'mail_flow', 'mail_persistworld', 'mail_gates', 'mail_thirdparty_fixture', "
            "'mail_robosuite', 'mail_robocasa', 'mail_reference')]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
