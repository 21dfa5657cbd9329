"""GrootPolicy against real ZMQ servers on loopback: `mail serve --protocol groot`, and
upstream-style servers written here from the wire format (msgpack + np.save), including
broken, slow and killed ones."""

import io
import json
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zmq

from mail_probe import (CAMERAS, ProbePolicy, episode_observations, free_port, run_episode,
                        spawn_probe)
from mail_sdk import Frame, Observation, Provenance
from mail_sdk.serving import RemotePolicyError, serve
from mail_groot.client import GrootPolicy
from mail_groot.codec import PickleWarning

LOST = {"H": (), "W": ("robot0_eye_in_hand",), "T": ("agentview", "sideview"),
        "B": tuple(c.name for c in CAMERAS)}
DIALECTS = [("n1.6", "flat"), ("n1.6", "nested"), ("n1.5", "flat")]
LANG = "annotation.human.task_description"  # robocasa 1.0.1's modality file and gym wrapper


@pytest.fixture
def probe_server():
    policy = ProbePolicy()
    server = serve(policy, "groot", port=0, name="probe").start()
    yield policy, server
    server.close()


def client(port, **kw) -> GrootPolicy:
    kw.setdefault("connect_timeout_s", 5.0)
    kw.setdefault("timeout_s", 10.0)
    return GrootPolicy(port=port, **kw)


# -- an upstream-style server, from the format alone -------------------------------------------

def _npy(a):
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=False)
    return buf.getvalue()


def _enc(obj):
    if isinstance(obj, np.ndarray):
        return {"__ndarray_class__": True, "as_npy": _npy(obj)}
    raise TypeError(type(obj))


def _dec(obj):
    if "__ndarray_class__" in obj:
        return np.load(io.BytesIO(obj["as_npy"]), allow_pickle=False)
    return obj


def _cfg(delta, keys):
    return {"__ModalityConfig_class__": True,
            "as_json": {"delta_indices": delta, "modality_keys": keys}}


ROBOCASA_MODALITY = {
    "video": _cfg([0], ["robot0_agentview_left", "robot0_agentview_right", "robot0_eye_in_hand"]),
    "state": _cfg([0], ["base_position", "base_rotation", "end_effector_position_relative",
                        "end_effector_rotation_relative", "gripper_qpos"]),
    "action": _cfg(list(range(16)), ["end_effector_position", "end_effector_rotation",
                                     "gripper_close", "base_motion", "control_mode"]),
    "language": _cfg([0], [LANG]),
}
DIMS = {"end_effector_position": 3, "end_effector_rotation": 3, "gripper_close": 1,
        "base_motion": 4, "control_mode": 1}


def robocasa_action(prefix="action."):
    """(1, 16, d) float32 parts whose entries encode (key, step, column)."""
    return {f"{prefix}{k}": (np.arange(16 * d, dtype=np.float32).reshape(1, 16, d)
                             + 1000 * i) for i, (k, d) in enumerate(DIMS.items())}


class UpstreamStyleServer:
    """A REP server behaving as Isaac-GR00T's PolicyServer. ``get_action(data)`` returns the
    reply object, or raw ``bytes`` sent as they are; ``slow`` delays the first n replies."""

    def __init__(self, get_action, modality=ROBOCASA_MODALITY, slow=(), api="n1.6"):
        self.get_action, self.modality, self.slow = get_action, modality, list(slow)
        self.requests = []
        self._ctx = zmq.Context()
        self._sock = self._ctx.socket(zmq.REP)
        self._sock.setsockopt(zmq.LINGER, 0)
        self.port = self._sock.bind_to_random_port("tcp://127.0.0.1")
        self._run = True
        self.api = api
        self._t = threading.Thread(target=self._loop, daemon=True)
        self._t.start()

    def _loop(self):
        while self._run:
            if not self._sock.poll(50):
                continue
            req = msgpack.unpackb(self._sock.recv(), object_hook=_dec)
            self.requests.append(req)
            ep = req.get("endpoint", "get_action")
            if ep == "ping":
                out = {"status": "ok", "message": "Server is running"}
            elif ep == "get_modality_config":
                out = self.modality
            elif ep == "reset" and self.api == "n1.6":
                out = {}
            elif ep == "get_action":
                if self.slow:
                    time.sleep(self.slow.pop(0))
                out = self.get_action(req["data"])
            else:
                out = {"error": f"Unknown endpoint: {ep}"}
            self._sock.send(out if isinstance(out, bytes) else msgpack.packb(out, default=_enc))

    def of(self, endpoint):
        return [r for r in self.requests if r["endpoint"] == endpoint]

    def close(self):
        self._run = False
        self._t.join(5)
        self._sock.close()
        self._ctx.term()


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


# -- the bar: same chunks in-process and through the wire ---------------------------------

@pytest.mark.parametrize("api, fmt", DIALECTS)
@pytest.mark.parametrize("condition", ["H", "W", "T", "B"])
def test_remote_chunks_are_bit_identical_to_in_process(probe_server, api, fmt, condition):
    _, server = probe_server
    remote = client(server.address[1], api=api, observation_format=fmt)
    local = ProbePolicy()
    assert remote.spec == local.spec  # configured from mail_info
    for seed in (0, 7):
        obs = episode_observations(seed, lost=LOST[condition])
        want, got = run_episode(local, seed, obs), run_episode(remote, seed, obs)
        for w, g in zip(want, got):
            assert g.dtype == np.float64 and np.array_equal(w, g), f"seed {seed}"
    remote.close()


def test_torch_serializer_end_to_end_only_when_opted_in():
    with pytest.warns(PickleWarning):
        server = serve(ProbePolicy(), "groot", port=0, serializer="torch",
                       allow_pickle=True).start()
    try:
        with pytest.raises(ValueError, match="allow_pickle: true"):
            client(server.address[1], serializer="torch")
        with pytest.warns(PickleWarning):
            remote = client(server.address[1], serializer="torch", allow_pickle=True)
        obs = episode_observations(2, lost=LOST["W"])
        assert all(np.array_equal(w, g) for w, g in zip(run_episode(ProbePolicy(), 2, obs),
                                                        run_episode(remote, 2, obs)))
        remote.close()
    finally:
        server.close()


# -- talking to an Isaac-GR00T server (RoboCasa365 preset) ---------------------------------

@pytest.mark.parametrize("api, fmt", DIALECTS)
def test_robocasa365_request_format_and_action_assembly(api, fmt):
    nested = fmt == "nested"

    def get_action(data):
        parts = robocasa_action(prefix="" if nested else "action.")
        return [parts, {}] if api == "n1.6" else parts

    srv = UpstreamStyleServer(get_action, api=api)
    try:
        g = client(srv.port, preset="robocasa365", api=api, observation_format=fmt,
                   api_token="tok", replan_steps=8)
        assert g.spec.action_dim == 12 and g.spec.horizon == 8 and g.spec.proprio_dim == 16
        obs = robocasa_observation(wrist_missing=True)
        g.reset(3, obs.instruction)
        chunk = g.act(obs)
        req = srv.of("get_action")[-1]
        assert req["api_token"] == "tok"
        data = req["data"]
        if api == "n1.6":
            assert set(data) == {"observation", "options"} and data["options"] is None
            o = data["observation"]
            assert len(srv.of("reset")) == 1 and srv.of("reset")[0]["data"] == {"options": None}
        else:
            o = data
            assert srv.of("reset") == []  # N1.5 has no reset endpoint
        video = o["video"] if nested else {k[6:]: v for k, v in o.items() if k.startswith("video.")}
        state = o["state"] if nested else {k[6:]: v for k, v in o.items() if k.startswith("state.")}
        assert set(video) == {"robot0_agentview_left", "robot0_agentview_right",
                              "robot0_eye_in_hand"}
        for v in video.values():
            assert v.shape == (1, 1, 256, 256, 3) and v.dtype == np.uint8
        np.testing.assert_array_equal(video["robot0_agentview_left"][0, 0],
                                      obs.frames["robot0_agentview_left"].pixels)
        assert not video["robot0_eye_in_hand"].any()  # zero placeholder
        assert not any("availability" in str(k) for k in o)  # plain server: no extra keys
        slices = {"base_position": (0, 3), "base_rotation": (3, 7),
                  "end_effector_position_relative": (7, 10),
                  "end_effector_rotation_relative": (10, 14), "gripper_qpos": (14, 16)}
        for k, (a, b) in slices.items():
            assert state[k].dtype == np.float32 and state[k].shape == (1, 1, b - a)
            np.testing.assert_array_equal(state[k][0, 0], obs.proprio[a:b].astype(np.float32))
        if nested:
            assert o["language"] == {LANG: [["open the drawer"]]}
        else:
            assert o[LANG] == ["open the drawer"]
        parts = robocasa_action(prefix="")
        want = np.concatenate([parts[k][0] for k in DIMS], axis=1)[:8]
        want[:, [6, 11]] = np.where(want[:, [6, 11]] >= 0.5, 1.0, -1.0)  # gripper, mode
        np.testing.assert_array_equal(chunk.actions, want)
        g.close()
    finally:
        srv.close()


GOLDEN = (Path(__file__).resolve().parents[3] / "envs/robocasa/tests/golden" /
          "robocasa-1.0.1-reference.json")


def test_robocasa365_preset_equals_robocasas_gym_wrapper_dimension_by_dimension():
    """State keys sent and env actions decoded equal what robocasa 1.0.1's own gym wrapper
    (PandaOmronKeyConverter.map_obs / unmap_action, the Kitchen controller's action split)
    makes of the same robot state and the same GR00T outputs; golden produced by
    `.venv-robocasa/bin/python envs/robocasa/tests/robocasa_probe.py GOLDEN` and checked
    against robocasa there by envs/robocasa/tests/test_robocasa_real.py."""
    golden = json.loads(GOLDEN.read_text())
    samples = golden["actions"]
    dims = {k.removeprefix("action."): len(v) for k, v in samples[0]["model"].items()}
    chunk = {f"action.{k}": np.array([[samples[i % len(samples)]["model"][f"action.{k}"]
                                       for i in range(16)]]) for k in dims}
    srv = UpstreamStyleServer(lambda data: chunk, api="n1.5")
    try:
        g = client(srv.port, preset="robocasa365", api="n1.5", replan_steps=16)
        for sample in golden["states"]:
            obs = robocasa_observation()
            obs = obs.model_copy(update={"proprio": np.array(sample["proprio"])})
            actions = g.act(obs).actions
            sent = srv.of("get_action")[-1]["data"]
            assert {k for k in sent if k.startswith("state.")} == set(sample["groot"])
            for key, want in sample["groot"].items():
                np.testing.assert_allclose(sent[key][0, 0], want, rtol=0, atol=1e-6)
            assert LANG in sent
        for i, sample in enumerate(samples):
            np.testing.assert_allclose(actions[i], sample["env"], rtol=0, atol=1e-12)
        g.close()
    finally:
        srv.close()


def test_availability_flags_for_a_mint_patched_server():
    srv = UpstreamStyleServer(lambda d: [robocasa_action(), {}])
    try:
        g = client(srv.port, preset="robocasa365", send_availability=True,
                       observation_format="flat")
        g.reset(0, "x")
        g.act(robocasa_observation(wrist_missing=True))
        o = srv.of("get_action")[-1]["data"]["observation"]
        assert o["availability.robot0_eye_in_hand"].tolist() == [[False]]
        assert o["availability.robot0_agentview_left"].tolist() == [[True]]
        g.close()
    finally:
        srv.close()


def test_layout_that_the_server_does_not_serve_is_refused():
    modality = {**ROBOCASA_MODALITY, "state": _cfg([0], ["joint_position"])}
    srv = UpstreamStyleServer(lambda d: [robocasa_action(), {}], modality=modality)
    try:
        with pytest.raises(ValueError, match=r"state keys \['base_position', .*are not served "
                                             r"\(server has \['joint_position'\]\)"):
            client(srv.port, preset="robocasa365")
    finally:
        srv.close()


def test_auto_preset_needs_a_mail_server():
    srv = UpstreamStyleServer(lambda d: [robocasa_action(), {}])
    try:
        with pytest.raises(ValueError, match="not a `mail serve` server.*preset: robocasa365"):
            client(srv.port)
    finally:
        srv.close()


# -- failures: each one clear error ---------------------------------------------------------

NAN = robocasa_action()
NAN["action.base_motion"] = NAN["action.base_motion"].copy()
NAN["action.base_motion"][0, 3, 1] = np.nan


@pytest.mark.parametrize("reply, match", [
    ([{k: v for k, v in robocasa_action().items() if "gripper" not in k}, {}],
     r"no 'action.gripper_close' \(keys: "),
    ([{**robocasa_action(), "action.base_motion": np.zeros((1, 16, 3), np.float32)}, {}],
     r"'action.base_motion' has shape \(16, 3\), expected \(1, H, 4\) or \(H, 4\)"),
    ([{k: v[:, :10] for k, v in robocasa_action().items()}, {}],
     "chunk of 10 actions, expected 16"),
    ([NAN, {}], r"NaN/inf in 'action.base_motion', rows \[3\]"),
    ([{**robocasa_action(), "action.control_mode": "on"}, {}], "must be a numeric array, got str"),
    (robocasa_action(), r"N1.6 get_action returns \[action, info\], got dict"),
    ([[1, 2], {}], "expected a map of action.\\* arrays, got list"),
    ({"error": "CUDA out of memory"}, "server error: CUDA out of memory"),
    (b"ERROR", "server answered ERROR"),
    (b"\xc1\xc1", "malformed reply: not a msgpack message"),
])
def test_malformed_replies_fail_with_one_clear_error(reply, match):
    srv = UpstreamStyleServer(lambda d: reply)
    try:
        g = client(srv.port, preset="robocasa365")
        g.reset(0, "x")
        with pytest.raises(RemotePolicyError, match=match) as e:
            g.act(robocasa_observation())
        assert f"tcp://127.0.0.1:{srv.port}" in str(e.value)
        g.close()
    finally:
        srv.close()


def test_server_error_is_reported_and_the_server_keeps_serving():
    server = serve(ProbePolicy(fail_on_query=1), "groot", port=0).start()
    try:
        g = client(server.address[1])
        obs = episode_observations(1)
        g.reset(0, obs[0].instruction)
        g.act(obs[0])
        with pytest.raises(RemotePolicyError, match=r"get_action \(query 1\): server error: "
                                                    "RuntimeError: probe policy fails on query 1"):
            g.act(obs[1])
        assert g.act(obs[2]).actions.shape == (8, 7)
        g.close()
    finally:
        server.close()


def test_api_token():
    server = serve(ProbePolicy(), "groot", port=0, api_token="s3cret").start()
    try:
        with pytest.raises(RemotePolicyError, match="Unauthorized: Invalid API token"):
            client(server.address[1])
        g = client(server.address[1], api_token="s3cret")
        obs = episode_observations(0)
        g.reset(0, obs[0].instruction)
        assert g.act(obs[0]).actions.shape == (8, 7)
        g.close()
    finally:
        server.close()


def test_receive_timeout_resets_the_socket_so_the_client_recovers():
    """Upstream's REQ client blocks forever here; ours gives up, resets, and works again."""
    srv = UpstreamStyleServer(lambda d: [robocasa_action(), {}], slow=[1.5])
    try:
        g = client(srv.port, preset="robocasa365", timeout_s=0.2, retries=0)
        g.reset(0, "x")
        t0 = time.monotonic()
        with pytest.raises(RemotePolicyError, match=r"get_action \(query 5\): no reply within "
                                                    r"0.2s \(1 attempt\(s\), socket reset"):
            g.act(robocasa_observation())
        assert time.monotonic() - t0 < 1.2  # gave up long before the server answered
        time.sleep(1.6)  # the server finishes the slow request (its reply goes nowhere)
        assert g.act(robocasa_observation()).actions.shape == (16, 12)
        g.close()
    finally:
        srv.close()


def test_retry_after_a_timeout_succeeds():
    # attempt 1 times out at 0.6 s; the server is free at 0.7 s, well inside attempt 2
    srv = UpstreamStyleServer(lambda d: [robocasa_action(), {}], slow=[0.7])
    try:
        g = client(srv.port, preset="robocasa365", timeout_s=0.6, retries=1)
        g.reset(0, "x")
        assert g.act(robocasa_observation()).actions.shape == (16, 12)
        assert len(srv.of("get_action")) == 2  # sent twice, answered once to us
        g.close()
    finally:
        srv.close()


def test_server_killed_mid_episode():
    with spawn_probe("groot") as (proc, port):
        g = client(port, timeout_s=0.5, retries=1)
        obs = episode_observations(2)
        want = run_episode(ProbePolicy(), 0, obs[:2])
        g.reset(0, obs[0].instruction)
        assert all(np.array_equal(w, g.act(o).actions) for w, o in zip(want, obs[:2]))
        proc.kill()
        proc.wait(10)
        t0 = time.monotonic()
        with pytest.raises(RemotePolicyError, match=r"get_action \(query 2\): no reply within "
                                                    r"0.5s \(2 attempt\(s\)"):
            g.act(obs[2])
        assert time.monotonic() - t0 < 3
        g.close()


def test_nothing_listening_fails_within_the_connect_timeout():
    port = free_port()
    t0 = time.monotonic()
    with pytest.raises(RemotePolicyError, match=r"ping \(connect\): no reply within 0.5s"):
        GrootPolicy(port=port, connect_timeout_s=0.5)
    assert time.monotonic() - t0 < 3


def test_n15_nested_is_a_config_error():
    with pytest.raises(ValueError, match="N1.5 servers take the flat observation only"):
        GrootPolicy(port=5555, api="n1.5", observation_format="nested")


def test_an_upstream_style_client_drives_mail_serve(probe_server):
    """Raw REQ socket + the wire format alone, as Isaac-GR00T's PolicyClient would talk."""
    _, server = probe_server
    ctx = zmq.Context()
    sock = ctx.socket(zmq.REQ)
    sock.setsockopt(zmq.LINGER, 0)
    sock.setsockopt(zmq.RCVTIMEO, 10000)
    sock.connect(f"tcp://127.0.0.1:{server.address[1]}")

    def call(endpoint, data=None):
        req = {"endpoint": endpoint} if data is None else {"endpoint": endpoint, "data": data}
        sock.send(msgpack.packb(req, default=_enc))
        return msgpack.unpackb(sock.recv(), object_hook=_dec)

    try:
        assert call("ping") == {"status": "ok", "message": "Server is running"}
        cfg = call("get_modality_config")
        assert cfg["video"]["__ModalityConfig_class__"] is True
        assert cfg["video"]["as_json"]["modality_keys"] == [c.name for c in CAMERAS]
        assert cfg["action"]["as_json"]["delta_indices"] == list(range(8))
        assert call("foo") == {"error": "ValueError: Unknown endpoint: foo"}
        obs = episode_observations(6)
        local = ProbePolicy()
        chunks = []
        for _ in range(2):  # each reset starts a new episode on the server (seed 0)
            assert call("reset", {"options": None}) == {}
            o = obs[0]
            flat = {f"video.{n}": f.pixels[None, None] for n, f in o.frames.items()}
            flat.update({"state.proprio": o.proprio[None, None], "task": [o.instruction]})
            action, info = call("get_action", {"observation": flat, "options": None})
            assert action["action.vector"].shape == (1, 8, 7)
            assert action["action.vector"].dtype == np.float64  # mail layout keeps float64
            assert info["server_timing"]["infer_ms"] >= 0
            chunks.append(action["action.vector"][0])
        local.reset(0, obs[0].instruction)
        want = local.act(obs[0].model_copy(update={"step": 0, "query": 0})).actions
        assert np.array_equal(chunks[0], want) and np.array_equal(chunks[1], want)
    finally:
        sock.close()
        ctx.term()
