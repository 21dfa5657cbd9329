"""The packaging contract (issue: "a small core by packaging").

* The core (``mail_sdk``) imports no plugin distribution and no simulator or model stack.
* A plugin imports only the core's public names; a leading underscore never crosses a
  distribution line (nor does it between two plugins).
* In a bare venv, the root distribution alone gives a working ``import mail_sdk``, ``mail
  plugins``, ``mail run`` (on the toy suite of the test plugins) and ``mail report`` on a store,
  with neither torch nor robosuite installed, under numpy 1.26 and under numpy 2.x.
"""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "mail_sdk"
# Never imported by the core: the simulators and model stacks live in plugin environments.
HEAVY = {"torch", "robosuite", "mujoco", "robocasa", "libero", "lerobot", "h5py", "mink"}


def _distributions() -> dict[str, Path]:
    """Every plugin distribution of the repository: top-level package → its folder."""
    out = {}
    for pyproject in ROOT.glob("*/**/pyproject.toml"):
        if any(p.startswith(".venv") or p == ".test-plugins" for p in pyproject.parts):
            continue
        include = tomllib.loads(pyproject.read_text())["tool"]["setuptools"]["packages"]["find"]
        for pattern in include["include"]:
            out[pattern.rstrip("*")] = pyproject.parent
    return out


PLUGINS = _distributions()


def _imports(path: Path):
    """(module, names, line) of every import in a file; relative imports are resolved to None."""
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, (), node.lineno
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module, tuple(a.name for a in node.names), node.lineno


def test_the_repository_has_the_plugin_distributions_the_design_names():
    assert {"mail_robosuite", "mail_robocasa", "mail_reference", "mail_openpi", "mail_groot",
            "mail_lerobot", "mail_vla_eval", "mail_flow", "mail_persistworld",
            "mail_gates"} <= set(PLUGINS)


def test_the_core_imports_no_plugin_and_no_heavy_stack():
    bad = []
    for path in CORE.rglob("*.py"):
        for module, _, line in _imports(path):
            top = module.split(".")[0]
            if top in PLUGINS or top in HEAVY:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {module}")
    assert not bad, "\n".join(bad)


def _private(module: str, names: tuple[str, ...]) -> list[str]:
    parts = module.split(".")[1:]
    out = [module] if any(p.startswith("_") for p in parts) else []
    return out + [f"{module}.{n}" for n in names if n.startswith("_") and n != "__version__"]


def test_plugins_import_only_public_names_of_other_distributions():
    bad = []
    for package, folder in PLUGINS.items():
        for path in (folder / package).rglob("*.py"):
            for module, names, line in _imports(path):
                top = module.split(".")[0]
                if top == package or (top not in PLUGINS and top != "mail_sdk"):
                    continue
                for name in _private(module, names):
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports private {name}")
    assert not bad, "\n".join(bad)


TOY_ARMS = """\
arms:
  - name: servo
    policy: {name: toy-servo}
"""


@pytest.mark.slow
@pytest.mark.parametrize("numpy", ["numpy==1.26.4", "numpy>=2,<3"])
def test_the_core_alone_works_in_a_bare_venv(numpy, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py, mail = venv / "bin" / "python", venv / "bin" / "mail"
    pip = [str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check"]
    subprocess.run([*pip, numpy], check=True, capture_output=True)
    # A real (non-editable) install of the root distribution: what its wheel ships is tested.
    # Built from a copy, so the build leaves nothing in the checkout.
    src = tmp_path / "src"
    shutil.copytree(CORE, src / "mail_sdk", ignore=shutil.ignore_patterns("__pycache__"))
    for f in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / f, src / f)
    r = subprocess.run([*pip, str(src)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}

    probe = textwrap.dedent("""
        import importlib, pkgutil, sys
        import numpy, mail_sdk
        optional = {"ray", "matplotlib", "pyarrow", "cv2", "imageio", "gymnasium"}
        for m in pkgutil.walk_packages(mail_sdk.__path__, "mail_sdk."):
            if m.name.endswith(".__main__"):
                continue
            if m.name == "mail_sdk.bench.gym_wrapper":  # the gymnasium integration (extra)
                try:
                    importlib.import_module(m.name)
                except ImportError as e:
                    assert "pip install" in str(e) and "gymnasium" in str(e), e
                continue
            importlib.import_module(m.name)
        loaded = {n.split(".")[0] for n in sys.modules}
        assert not loaded & {"torch", "robosuite", "mujoco"}, loaded
        assert not loaded & optional, loaded & optional
        print(numpy.__version__)
    """)
    r = subprocess.run([str(py), "-c", probe], capture_output=True, text=True, env=env,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip().startswith("1.26." if "1.26" in numpy else "2."), r.stdout

    r = subprocess.run([str(mail), "plugins"], capture_output=True, text=True, env=env)
    assert r.returncode == 0 and "no plugin" in r.stdout.lower(), r.stdout + r.stderr

    # `mail demo` names what it needs and where it comes from, and runs nothing.
    r = subprocess.run([str(mail), "demo", "--store", str(tmp_path / "demo.sqlite")],
                       capture_output=True, text=True, env=env, cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    for line in ("suite 'embedded': mail-robosuite[embedded]  (envs/robosuite)",
                 "policy 'reference': mail-reference  (policies/reference)",
                 "predictor 'flow': mail-flow  (predictors/flow)",
                 "gate 'world-model': mail-gates  (gates)"):
        assert line in r.stderr, r.stderr
    assert not (tmp_path / "demo.sqlite").exists()

    # The bench engine and the store, on the toy suite of the test-only plugins.
    (tmp_path / "toy.yaml").write_text(TOY_ARMS)
    store = tmp_path / "toy.sqlite"
    env_toy = dict(os.environ)  # the root conftest put the test-only plugins on PYTHONPATH
    r = subprocess.run([str(mail), "run", "toy.yaml", "--suite", "toy", "--tasks", "reach",
                        "--scenes", "3", "--workers", "0", "--store", str(store),
                        "--no-progress"], capture_output=True, text=True, env=env_toy,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    r = subprocess.run([str(mail), "report", str(store), "--resamples", "200"],
                       capture_output=True, text=True, env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "S_MAIL" in r.stdout and "servo" in r.stdout, r.stdout
