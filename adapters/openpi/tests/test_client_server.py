"""OpenPIPolicy against real websocket servers on loopback: `mail serve`, and servers built
from openpi-client's own pieces, including broken, slow and killed ones."""

import json
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from openpi_client import msgpack_numpy as upstream
from openpi_client.websocket_client_policy import WebsocketClientPolicy
from websockets.sync.server import serve as ws_serve

from mail_probe import CAMERAS, ProbePolicy, episode_observations, free_port, run_episode, \
    spawn_probe, spawned
from mail_sdk import CameraSpec, Frame, Observation, Provenance, Role
from mail_sdk.check import check_policy
from mail_sdk.serving import RemotePolicyError, serve
from mail_openpi.client import OpenPIPolicy
from mail_openpi.keys import resize_with_pad

LOST = {"H": (), "W": ("robot0_eye_in_hand",), "T": ("agentview", "sideview"),
        "B": tuple(c.name for c in CAMERAS)}


@pytest.fixture
def probe_server():
    policy = ProbePolicy()
    server = serve(policy, "openpi", port=0, name="probe").start()
    yield policy, server
    server.close()


def client(port, **kw) -> OpenPIPolicy:
    kw.setdefault("connect_timeout_s", 5.0)
    kw.setdefault("timeout_s", 10.0)
    return OpenPIPolicy(port=port, **kw)


class UpstreamStyleServer:
    """A websocket policy server assembled from openpi-client's msgpack_numpy, behaving as
    openpi's WebsocketPolicyServer; ``reply(obs)`` returns a dict, raw bytes, or a str
    (sent as the error text frame, then close 1011)."""

    def __init__(self, reply, metadata=None):
        self.reply, self.requests = reply, []
        self.metadata = metadata or {"robot": "panda_omron"}
        self._srv = ws_serve(self._handle, "127.0.0.1", 0, compression=None, max_size=None)
        self.port = self._srv.socket.getsockname()[1]
        self._t = threading.Thread(target=self._srv.serve_forever, daemon=True)
        self._t.start()

    def _handle(self, ws):
        from websockets.exceptions import ConnectionClosed
        ws.send(upstream.Packer().pack(self.metadata))
        try:
            while True:
                obs = upstream.unpackb(ws.recv())
                self.requests.append(obs)
                out = self.reply(obs)
                if isinstance(out, str):
                    ws.send(out)
                    ws.close(code=1011, reason="Internal server error.")
                    return
                ws.send(out if isinstance(out, bytes) else upstream.Packer().pack(out))
        except ConnectionClosed:
            return

    def close(self):
        self._srv.shutdown()
        for c in list(self._srv.connections):
            c.close()
        self._t.join(5)


# -- the bar: same chunks in-process and through the wire ---------------------------------

@pytest.mark.parametrize("condition", ["H", "W", "T", "B"])
def test_remote_chunks_are_bit_identical_to_in_process(probe_server, condition):
    _, server = probe_server
    remote = client(server.address[1])
    local = ProbePolicy()
    assert remote.spec == local.spec  # configured from the server's metadata
    for seed in (0, 7):
        obs = episode_observations(seed, lost=LOST[condition])
        want = run_episode(local, seed, obs)
        got = run_episode(remote, seed, obs)
        for w, g in zip(want, got):
            assert g.dtype == np.float64 and w.dtype == np.float64
            assert np.array_equal(w, g), f"seed {seed}: remote chunk differs"
    remote.close()


def test_the_seed_reaches_the_served_policy(probe_server):
    policy, server = probe_server
    remote = client(server.address[1])
    obs = episode_observations(3)
    a = run_episode(remote, 11, obs)
    b = run_episode(remote, 12, obs)
    assert policy.resets[-2:] == [(11, "lift the cube"), (12, "lift the cube")]
    assert not np.array_equal(a[0], b[0])  # the seed matters, so the pairing is real
    remote.close()


def test_checker_passes_through_the_wire(probe_server):
    """`mail check`'s suite (all availability patterns, seed determinism, eq. 11 masks)."""
    remote = client(probe_server[1].address[1])
    failed = [r for r in check_policy(remote) if not r.ok]
    assert not failed, failed
    remote.close()


def test_upstream_openpi_client_drives_mail_serve(probe_server):
    _, server = probe_server
    up = WebsocketClientPolicy("127.0.0.1", server.address[1])
    meta = up.get_server_metadata()["mail_sdk"]
    assert meta["policy"] == "probe" and meta["spec"]["action_dim"] == 7
    obs = episode_observations(5)[0]
    keys = meta["keys"]
    req = {keys["images"][n]: f.pixels for n, f in obs.frames.items()}
    req.update({keys["state"]: obs.proprio, keys["prompt"]: obs.instruction})
    reply = up.infer(req)
    local = ProbePolicy()
    local.reset(0, obs.instruction)  # a client without episode info: seed 0
    want = local.act(obs.model_copy(update={"step": 0, "query": 0})).actions
    assert np.array_equal(reply["actions"], want)
    assert reply["server_timing"]["infer_ms"] >= 0


def test_bad_request_gets_an_error_frame_upstream_clients_understand(probe_server):
    up = WebsocketClientPolicy("127.0.0.1", probe_server[1].address[1])
    with pytest.raises(RuntimeError, match="camera 'robot0_eye_in_hand': request has no "
                                           "'observation/robot0_eye_in_hand'"):
        up.infer({"prompt": "x"})


# -- talking to an openpi server (RoboCasa365 preset) ------------------------------------

def robocasa_observation(wrist_missing=False):
    rng = np.random.default_rng(4)
    frames = {}
    for name in ("robot0_agentview_left", "robot0_agentview_right", "robot0_eye_in_hand"):
        if wrist_missing and name == "robot0_eye_in_hand":
            frames[name] = Frame.missing(name, step=40)
        else:
            frames[name] = Frame(camera=name, provenance=Provenance.CAMERA, step=40,
                                 pixels=rng.integers(0, 256, (256, 256, 3), dtype=np.uint8))
    return Observation(frames=frames, proprio=rng.normal(size=16), instruction="open the drawer",
                       step=40, query=5)


def lerobot_chunk(obs=None):
    return {"actions": np.arange(50 * 12, dtype=np.float32).reshape(50, 12) / 300 - 0.3}


@pytest.mark.parametrize("replan_steps", [None, 8])
def test_robocasa365_request_keys_images_and_action_layout(replan_steps):
    srv = UpstreamStyleServer(lerobot_chunk)
    try:
        kw = {"replan_steps": replan_steps} if replan_steps else {}
        pi = client(srv.port, preset="robocasa365", **kw)
        assert pi.spec.action_dim == 12 and pi.spec.horizon == (replan_steps or 50)
        assert pi.spec.proprio_dim == 16
        assert {c.name: c.role for c in pi.spec.cameras} == {
            "robot0_agentview_left": Role.THIRD_PERSON,
            "robot0_agentview_right": Role.THIRD_PERSON, "robot0_eye_in_hand": Role.WRIST}
        obs = robocasa_observation(wrist_missing=True)
        chunk = pi.act(obs)
        req = srv.requests[-1]
        assert set(req) == {"observation/image", "observation/right_image",
                            "observation/wrist_image", "observation/state", "prompt",
                            "observation/availability"}  # no mail/episode: not `mail serve`
        left = obs.frames["robot0_agentview_left"].pixels
        np.testing.assert_array_equal(req["observation/image"], resize_with_pad(left, 224, 224))
        assert req["observation/wrist_image"].shape == (224, 224, 3)
        assert not req["observation/wrist_image"].any()  # zero placeholder
        assert req["observation/availability"] == {"observation/image": True,
                                                   "observation/right_image": True,
                                                   "observation/wrist_image": False}
        # the benchmark client's state: eef_pos_rel, eef_quat_rel, base_pos, base_quat, gripper
        p = obs.proprio
        np.testing.assert_array_equal(req["observation/state"],
                                      np.concatenate([p[7:14], p[0:7], p[14:16]]))
        assert req["prompt"] == "open the drawer"
        # actions in env order as they come; gripper (6) and mode (11) thresholded at 0.5
        want = lerobot_chunk()["actions"][:pi.spec.horizon].astype(np.float64)
        want[:, [6, 11]] = np.where(want[:, [6, 11]] >= 0.5, 1.0, -1.0)
        np.testing.assert_array_equal(chunk.actions, want)
        assert set(np.unique(chunk.actions[:, [6, 11]])) <= {-1.0, 1.0}
        assert "round_trip_ms" in chunk.metadata["remote"]
        pi.close()
    finally:
        srv.close()


GOLDEN = (Path(__file__).resolve().parents[3] / "envs/robocasa/tests/golden" /
          "robocasa-1.0.1-reference.json")


def test_robocasa365_preset_against_robocasa_dimension_by_dimension():
    """The state sent is the benchmark client's concatenation of robosuite's observables, and
    decoded actions equal the env actions robocasa 1.0.1's own gym wrapper steps (unmap_action,
    then the Kitchen controller's split) for the same outputs in env order (robocasa's
    ACTION_KEY_ORDERING_HDF5); golden produced by `.venv-robocasa/bin/python
    envs/robocasa/tests/robocasa_probe.py GOLDEN`, checked against robocasa by
    envs/robocasa/tests/test_robocasa_real.py."""
    golden = json.loads(GOLDEN.read_text())
    order = ("end_effector_position", "end_effector_rotation", "gripper_close", "base_motion",
             "control_mode")  # robocasa's ACTION_KEY_ORDERING_HDF5
    rows = [np.concatenate([s["model"][f"action.{k}"] for k in order]) for s in golden["actions"]]
    srv = UpstreamStyleServer(lambda obs: {"actions": np.array([rows[i % len(rows)]
                                                                for i in range(50)])})
    try:
        pi = client(srv.port, preset="robocasa365", replan_steps=len(rows))
        for sample in golden["states"]:
            obs = robocasa_observation().model_copy(update={"proprio": np.array(sample["proprio"])})
            actions = pi.act(obs).actions
            g = sample["groot"]  # robosuite's observables, named as robocasa's gym wrapper does
            want = np.concatenate([g["state.end_effector_position_relative"],
                                   g["state.end_effector_rotation_relative"],
                                   g["state.base_position"], g["state.base_rotation"],
                                   g["state.gripper_qpos"]])
            np.testing.assert_allclose(srv.requests[-1]["observation/state"], want, rtol=0,
                                       atol=1e-6)
        for i, sample in enumerate(golden["actions"]):
            np.testing.assert_allclose(actions[i], sample["env"], rtol=0, atol=1e-12)
        pi.close()
    finally:
        srv.close()


def test_auto_preset_needs_a_mail_server():
    srv = UpstreamStyleServer(lerobot_chunk)
    try:
        with pytest.raises(ValueError, match="not a `mail serve` server.*preset: robocasa365"):
            client(srv.port)
    finally:
        srv.close()


# -- failures: each one clear error ---------------------------------------------------------

@pytest.mark.parametrize("reply, match", [
    ({"action": np.zeros((50, 12))}, r"no 'actions' key \(keys: \['action'\]\)"),
    ({"actions": np.zeros((50, 11), np.float32)}, "11 columns but action_indices reach 11"),
    ({"actions": np.zeros(50)}, r"must have shape \(H, D\), got \(50,\)"),
    ({"actions": np.zeros((2, 50, 12))}, r"must have shape \(H, D\), got \(2, 50, 12\)"),
    ({"actions": np.zeros((30, 12))}, "chunk of 30 actions, expected action_horizon=50"),
    ({"actions": np.where(np.eye(50, 12) > 0, np.nan, 0.0)}, r"NaN/inf in actions, rows \[0, 1,"),
    ({"actions": "zeros"}, "must be a numeric array, got str"),
    ({"actions": np.array([True] * 12 * 50).reshape(50, 12)}, "must be a numeric array, got bool"),
    ([1, 2, 3], "expected a map with 'actions', got list"),
    (b"\xc1not msgpack", "malformed reply to query 5: not a msgpack message"),
])
def test_malformed_replies_fail_with_one_clear_error(reply, match):
    srv = UpstreamStyleServer(lambda obs: reply)
    try:
        pi = client(srv.port, preset="robocasa365")
        with pytest.raises(RemotePolicyError, match=match) as e:
            pi.act(robocasa_observation())
        assert f"ws://127.0.0.1:{srv.port}" in str(e.value)
        pi.close()
    finally:
        srv.close()


def test_server_error_carries_its_traceback_and_the_run_goes_on():
    policy = ProbePolicy(fail_on_query=1)
    server = serve(policy, "openpi", port=0).start()
    try:
        remote = client(server.address[1])
        obs = episode_observations(1)
        remote.reset(0, obs[0].instruction)
        remote.act(obs[0])
        with pytest.raises(RemotePolicyError, match=r"failed on query 1:\nTraceback[\s\S]*"
                                                    r"probe policy fails on query 1 as asked"):
            remote.act(obs[1])
        assert remote.act(obs[2]).actions.shape == (8, 7)  # reconnected; next query served
        remote.close()
    finally:
        server.close()


def test_reply_timeout_is_bounded_and_retried():
    def slow(obs):
        time.sleep(1.5)
        return lerobot_chunk()

    srv = UpstreamStyleServer(slow)
    try:
        pi = client(srv.port, preset="robocasa365", timeout_s=0.2, retries=1)
        t0 = time.monotonic()
        with pytest.raises(RemotePolicyError, match=r"query 5 failed after 2 attempt\(s\): "
                                                    r"no reply within 0.2s"):
            pi.act(robocasa_observation())
        assert time.monotonic() - t0 < 1.4  # two bounded waits, not the server's 1.5 s each
        assert len(srv.requests) == 2  # the request was re-sent on a fresh connection
        pi.close()
    finally:
        srv.close()


def test_server_killed_mid_episode():
    with spawn_probe("openpi") as (proc, port):
        remote = client(port, connect_timeout_s=1.0, timeout_s=5.0)
        obs = episode_observations(2)
        remote.reset(0, obs[0].instruction)
        want = run_episode(ProbePolicy(), 0, obs[:2])
        remote.reset(0, obs[0].instruction)
        got = [remote.act(o).actions for o in obs[:2]]
        assert all(np.array_equal(w, g) for w, g in zip(want, got))
        proc.kill()
        proc.wait(10)
        t0 = time.monotonic()
        with pytest.raises(RemotePolicyError, match=r"query 2: connection lost .*then cannot "
                                                    r"reach openpi server"):
            remote.act(obs[2])
        assert time.monotonic() - t0 < 5
        remote.close()


def test_nothing_listening_fails_fast():
    port = free_port()
    t0 = time.monotonic()
    with pytest.raises(RemotePolicyError, match=f"cannot reach openpi server ws://127.0.0.1:{port}"
                                                r" within 0.5s.*mail serve"):
        OpenPIPolicy(port=port, connect_timeout_s=0.5)
    assert time.monotonic() - t0 < 3


def test_healthz_and_api_key():
    server = serve(ProbePolicy(), "openpi", port=0, api_key="s3cret").start()
    port = server.address[1]
    try:
        with pytest.raises(RemotePolicyError, match="refused the connection: HTTP 401"):
            client(port)
        remote = client(port, api_key="s3cret")
        assert remote.healthy()
        obs = episode_observations(0)
        remote.reset(0, obs[0].instruction)
        assert remote.act(obs[0]).actions.shape == (8, 7)
        remote.close()
    finally:
        server.close()
    assert not remote.healthy(timeout_s=0.5)


# -- the CLI ---------------------------------------------------------------------------------

def test_mail_serve_cli_serves_and_stops_on_sigterm():
    argv = [sys.executable, "-m", "mail_sdk.cli", "serve", "hold-still", "--protocol", "openpi",
            "--port", "0"]
    with spawned(argv) as (proc, port):
        remote = client(port)
        assert remote.metadata["mail_sdk"]["policy"] == "hold-still"
        obs = Observation(
            frames={c.name: Frame(camera=c.name, pixels=np.zeros(c.shape, np.uint8),
                                  provenance=Provenance.CAMERA, step=0)
                    for c in remote.spec.cameras},
            proprio=np.zeros(9), instruction="stay", step=0, query=0)
        remote.reset(0, "stay")
        assert np.array_equal(remote.act(obs).actions, np.zeros((4, 7)))
        remote.close()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(20) == 0
        assert "stopped" in proc.stdout.read()


def test_mail_serve_unknown_protocol_suggests_the_right_one(capsys):
    from mail_sdk.cli import main
    assert main(["serve", "hold-still", "--protocol", "opnpi"]) == 1
    err = capsys.readouterr().err
    assert "unknown protocol 'opnpi'. Did you mean 'openpi'?" in err


def test_camera_spec_of_preset_can_be_overridden():
    srv = UpstreamStyleServer(lerobot_chunk)
    try:
        cams = tuple(CameraSpec(name=n, role=r, height=96, width=160) for n, r in [
            ("robot0_agentview_left", Role.THIRD_PERSON),
            ("robot0_agentview_right", Role.THIRD_PERSON), ("robot0_eye_in_hand", Role.WRIST)])
        pi = client(srv.port, preset="robocasa365", cameras=cams)
        assert pi.spec.cameras == cams
        pi.close()
    finally:
        srv.close()
