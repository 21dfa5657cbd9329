"""The LIBERO suites with their simulator in .venv-libero (built by envs/libero/setup.sh), driven
from the harness's environment: frozen scenes equal to openpi's LIBERO evaluation (against
LIBERO's own env), exact forks across processes, `mail scenes`, and the whole ladder on a real
LIBERO task with the scripted expert through the env boundary."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[3]
PYTHON = ROOT / ".venv-libero" / "bin" / "python"
SUITE = "libero-spatial"
TASK = "pick_up_the_black_bowl_between_the_plate_and_the_ramekin_and_place_it_on_the_plate"
BUILD = f"bash envs/libero/setup.sh {SUITE} --task {TASK}"


def in_libero(code: str, *args: str, timeout: int = 900) -> dict:
    """Run ``code`` in .venv-libero (the suite in that process); its last line must be JSON."""
    r = subprocess.run([str(PYTHON), "-c", textwrap.dedent(code), *args], capture_output=True,
                       text=True, timeout=timeout, cwd="/",
                       env={"MAIL_ENV_PYTHON": "in-process", "MUJOCO_GL": "egl",
                            "PYOPENGL_PLATFORM": "egl", "PATH": "/usr/bin:/bin",
                            **{k: v for k, v in __import__("os").environ.items()
                               if k in ("HOME", "XDG_CACHE_HOME", "MAIL_SCENES_DIR",
                                        "OPENBLAS_CORETYPE")}})
    if r.returncode != 0:
        raise AssertionError(f"subprocess failed (rc {r.returncode}):\n{r.stderr[-4000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def mail(*args: str, timeout: int = 1200) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mail_sdk.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture(scope="module")
def libero():
    """.venv-libero with the frozen scenes of TASK; skipped (with the command) without them."""
    if not PYTHON.exists():
        pytest.skip(f"{PYTHON} is missing: build it with `{BUILD}`")
    built = in_libero("""
        import json
        from mail_sdk.plugins import make_suite
        s = make_suite("libero-spatial")
        print(json.dumps(s.store.exists() and "%s" in s.store.manifest["tasks"]))
        """ % TASK)
    if not built:
        pytest.skip(f"the frozen scenes of {SUITE}/{TASK} are not built: run `{BUILD}`")
    return PYTHON


def test_frozen_scenes_are_openpis_libero_episodes(libero):
    """Scene k = what openpi's examples/libero/main.py runs as episode k (env.seed(7), reset,
    set_init_state(k), 10 dummy steps), bit for bit; then the same actions give the same
    states, openpi's 8-D state and success; images are openpi's obs[...][::-1, ::-1], pixel for
    pixel."""
    out = in_libero("""
        import json, pathlib
        import numpy as np
        from libero.libero import benchmark, get_libero_path
        from libero.libero.envs import OffScreenRenderEnv
        from robosuite.utils.transform_utils import quat2axisangle
        from mail_sdk.plugins import make_suite

        ts = benchmark.get_benchmark_dict()["libero_spatial"]()
        i = [t.name for t in ts.tasks].index(%r)
        task, init = ts.get_task(i), ts.get_task_init_states(i)
        up = OffScreenRenderEnv(bddl_file_name=str(pathlib.Path(get_libero_path("bddl_files"))
                                / task.problem_folder / task.bddl_file),
                                camera_heights=256, camera_widths=256)
        suite = make_suite("libero-spatial")
        env = suite.make_env(task.name)  # its construction draws from np.random too: seed after
        up.seed(7)
        rng = np.random.default_rng(0)
        res = []
        for k in range(2):
            up.reset()
            up.set_init_state(init[k])
            for _ in range(10):
                obs, *_ = up.step([0.0] * 6 + [-1.0])
            env.reset(suite.scenes(task.name)[k])
            sim, ours = up.env.sim, env.sim
            r = {"state": bool(np.array_equal(sim.get_state().flatten(), ours.get_state().flatten())),
                 "fixtures": bool(np.array_equal(sim.model.body_pos, env.m.body_pos)),
                 "instruction": suite.task(task.name).instruction == task.language}
            same = {"state": True, "proprio": True, "success": True}
            for a in rng.uniform(-1, 1, (20, 7)):
                _, _, done, _ = up.step(a.tolist())
                env.step(a)
                # LIBERO reads its observations before a last forward (one 2 ms substep stale);
                # ours are of the integration state itself, so that a fork cannot differ.
                sim.forward()
                obs = up.env._get_observations(force_update=True)
                state = np.concatenate([obs["robot0_eef_pos"], quat2axisangle(obs["robot0_eef_quat"]),
                                        obs["robot0_gripper_qpos"]])
                p = env.proprio()
                same["proprio"] &= bool(np.array_equal(p[:8], state) and
                                        np.array_equal(p[8:], obs["robot0_eef_quat"]))
                same["state"] &= bool(np.array_equal(sim.get_state().flatten(),
                                                     ours.get_state().flatten()))
                same["success"] &= bool(done) == env.success()
            r["steps"] = same
            if k == 0:
                # Only before our renderer exists: robosuite 1.4's renderer does not make its GL
                # context current, so once ours has rendered, LIBERO's images are not its own.
                img = env.render(["agentview", "robot0_eye_in_hand"])
                for cam in ("agentview", "robot0_eye_in_hand"):
                    theirs = obs[cam + "_image"]
                    r[cam] = {name: bool(np.array_equal(img[cam], v)) for name, v in
                              {"rot180": theirs[::-1, ::-1], "flipud": theirs[::-1],
                               "raw": theirs}.items()}
            res.append(r)
        env.close()
        print(json.dumps(res))
        """ % TASK)
    for r in out:
        assert r["state"] and r["fixtures"] and r["instruction"], r
        assert r["steps"] == {"state": True, "proprio": True, "success": True}, r["steps"]
    for cam in ("agentview", "robot0_eye_in_hand"):  # the same pixels, openpi's orientation
        assert out[0][cam] == {"rot180": True, "flipud": False, "raw": False}, out[0]


def test_a_fork_restored_in_a_fresh_process_is_bit_identical_for_100_steps(libero, tmp_path):
    """Snapshot at step 50 of a scene; a fresh process restores it and runs the same 100
    actions: every state digest, the proprio and both cameras equal the original's."""
    code = """
        import hashlib, json, sys
        import numpy as np
        from mail_sdk.plugins import make_suite
        suite = make_suite("libero-spatial")
        env = suite.make_env(%r)
        snap_path, fork = sys.argv[1], sys.argv[2] == "fork"
        acts = np.random.default_rng(1).uniform(-1, 1, (150, 7))
        if fork:
            env.restore(open(snap_path, "rb").read())
        else:
            env.reset(suite.scenes(%r)[3])
            for a in acts[:50]:
                env.step(a)
            open(snap_path, "wb").write(env.snapshot())
        digests = []
        for a in acts[50:]:
            env.step(a)
            digests.append(env.state_digest())
        imgs = env.render(["agentview", "robot0_eye_in_hand"])
        print(json.dumps({"digests": digests, "proprio": env.proprio().tolist(),
                          "images": {k: hashlib.sha256(v.tobytes()).hexdigest() for k, v in imgs.items()},
                          "steps": env.steps, "success": env.success()}))
        """ % (TASK, TASK)
    snap = str(tmp_path / "fork.snap")
    original = in_libero(code, snap, "original")
    forked = in_libero(code, snap, "fork")
    assert len(original["digests"]) == 100 and original["steps"] == 150
    assert forked == original
    assert len(set(original["digests"])) > 90  # the robot really moved


def test_scenes_list_and_verify_from_the_harness_environment(libero):
    r = mail("scenes", "list", SUITE)
    assert r.returncode == 0, r.stderr
    assert f"{SUITE} (robosuite, Panda, 20 Hz, 256² images): 50 bench + 0 train" in r.stdout
    assert f"{TASK} horizon   220  {SUITE}" in r.stdout
    assert "agentview=third_person, robot0_eye_in_hand=wrist" in r.stdout
    data = yaml.safe_load((ROOT / "envs/libero/mail_libero/data" / f"{SUITE}.yaml").read_text())
    assert len(data["tasks"]) == 10 and all(t["horizon"] == 220 for t in data["tasks"])
    r = mail("scenes", "verify", SUITE)
    fails = [ln for ln in r.stdout.splitlines() if ln.startswith("FAIL")]
    # every built task verifies; a task not built yet is reported as exactly that
    assert all(ln.endswith("has no scenes") and TASK not in ln for ln in fails), r.stdout
    if not fails:
        assert r.returncode == 0 and f"{SUITE}: all 500 scenes verified" in r.stdout, r.stdout


@pytest.mark.slow
def test_the_ladder_runs_on_a_libero_task_through_the_env_boundary(libero, tmp_path):
    """healthy → nine cells → scores → report on a real LIBERO scene: the engine here, LIBERO
    in .venv-libero (the suite's declared interpreter), the scripted expert on snapshots."""
    arms = tmp_path / "expert.yaml"
    arms.write_text("arms:\n  - name: expert\n    policy: {name: libero-expert}\n"
                    "    query_interval: 8\n    horizon: 8\n")
    store = tmp_path / "libero.sqlite"
    r = mail("run", str(arms), "--suite", SUITE, "--tasks", TASK, "--scenes", "1",
             "--workers", "1", "--no-progress", "--store", str(store))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "healthy  1/1 scenes solved" in r.stdout, r.stdout
    for cell in ("W30", "W45", "W60", "T30", "T45", "T60", "B30", "B45", "B60"):
        assert f"{cell}      1/1 retained" in r.stdout, r.stdout
    rep = mail("report", str(store), "--no-figures")
    assert rep.returncode == 0, rep.stderr
    assert "| expert | 1.000 | 1.000 |" in rep.stdout and "**1.000**" in rep.stdout, rep.stdout
    assert f"| {TASK} | 1 |" in rep.stdout


@pytest.mark.slow
def test_the_pi05_arms_file_sends_what_openpis_libero_client_sends(libero, tmp_path):
    """examples/arms/libero.yaml against openpi-server's WebsocketPolicyServer (PyPI) serving a
    policy that reads a request as openpi's LiberoInputs does: at every query the state is
    openpi's 8-D LIBERO state of the env, the images 224² resize-with-pad of the 256² frames,
    the prompt the task's instruction; a chunk's first 5 actions are executed."""
    openpi_server = pytest.importorskip("openpi_server", reason="pip install openpi-server==0.1.0")
    import socket
    import threading

    import numpy as np
    from openpi_client import base_policy, image_tools

    class LiberoInputsLike(base_policy.BasePolicy):
        def __init__(self):
            self.seen = []

        def infer(self, obs: dict) -> dict:
            self.seen.append({"image": np.asarray(obs["observation/image"]),
                              "wrist": np.asarray(obs["observation/wrist_image"]),
                              "state": np.asarray(obs["observation/state"]),
                              "prompt": obs["prompt"]})
            return {"actions": np.tile([0.0] * 6 + [-1.0], (10, 1))}  # hold, gripper open

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    policy = LiberoInputsLike()
    server = openpi_server.WebsocketPolicyServer(policy, host="127.0.0.1", port=port)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    arms = yaml.safe_load((ROOT / "examples/arms/libero.yaml").read_text())
    arms["arms"] = arms["arms"][:1]
    arms["arms"][0]["policy"]["config"]["port"] = port
    (tmp_path / "pi05.yaml").write_text(yaml.safe_dump(arms))
    r = mail("run", str(tmp_path / "pi05.yaml"), "--suite", SUITE, "--tasks", TASK,
             "--scenes", "1", "--cells", "none", "--workers", "1", "--no-progress",
             "--store", str(tmp_path / "pi05.sqlite"))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "healthy  0/1 scenes solved" in r.stdout, r.stdout  # holding still solves nothing
    assert len(policy.seen) == 220 // 5  # replan_steps 5 over the 220-step episode limit
    first = policy.seen[0]
    want = in_libero("""
        import json
        from mail_sdk.plugins import make_suite
        s = make_suite("libero-spatial")
        env = s.make_env(%r)
        env.reset(s.scenes(%r)[0])
        img = env.render(["agentview", "robot0_eye_in_hand"])
        print(json.dumps({"state": env.proprio()[:8].tolist(),
                          **{k: v.tobytes().hex() for k, v in img.items()}}))
        env.close()
        """ % (TASK, TASK))
    np.testing.assert_array_equal(first["state"], want["state"])
    for key, cam in (("image", "agentview"), ("wrist", "robot0_eye_in_hand")):
        frame = np.frombuffer(bytes.fromhex(want[cam]), np.uint8).reshape(256, 256, 3)
        np.testing.assert_array_equal(first[key], image_tools.convert_to_uint8(
            image_tools.resize_with_pad(frame, 224, 224)), err_msg=cam)
    assert first["prompt"] == yaml.safe_load((ROOT / "envs/libero/mail_libero/data" /
                                              f"{SUITE}.yaml").read_text())["tasks"][0]["instruction"]
    assert first["image"].std() > 10  # a real scene, not a placeholder
