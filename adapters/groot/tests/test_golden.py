"""Our GR00T wire code against bytes written by Isaac-GR00T's own serializers.

``golden/<revision>/*.msgpack`` come from N1.5's ``gr00t/eval/service.py`` and the two
revisions of N1.6's ``gr00t/policy/server_client.py`` (``golden/README.md`` says how);
``golden/messages.py`` holds the same messages as values. Both directions: our decoder
reads upstream bytes, our encoder writes upstream bytes; our client, with its default
config, talks to a server that answers with upstream bytes; ``mail serve`` answers upstream
client requests with upstream replies (same shapes, dtypes, tags and wire revision).
"""

import sys
import threading
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zmq

from mail_sdk import ActionChunk, CameraSpec, Frame, Observation, PolicySpec, Provenance, Role
from mail_sdk.serving import serve
from mail_groot.client import GrootPolicy
from mail_groot.codec import MODALITY_TAG, MODALITY_TAG_MNP, ModalityConfig, MsgpackSerializer
from mail_groot.layout import ROBOCASA365

GOLDEN = Path(__file__).parent / "golden"
sys.path.insert(0, str(GOLDEN))
import messages as M  # noqa: E402

CAMS = tuple(CameraSpec(name=n, role=Role.WRIST if "hand" in n else Role.THIRD_PERSON,
                        height=M.H, width=M.W) for n in M.CAMERAS)


def golden(rev: str, name: str) -> bytes:
    return (GOLDEN / rev / f"{name}.msgpack").read_bytes()


def expected(rev: str) -> dict:
    out = dict(M.messages(rev))
    out["modality_config.reply"] = {m: ModalityConfig(**f) for m, f in M.modality(rev).items()}
    return out


def same(a, b) -> bool:
    """Deep equality that also compares types, dtypes and shapes."""
    if isinstance(a, np.ndarray):
        return (isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape
                and np.array_equal(a, b))
    if isinstance(a, dict):
        return isinstance(b, dict) and list(a) == list(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return (isinstance(b, (list, tuple)) and len(a) == len(b)
                and all(same(x, y) for x, y in zip(a, b)))
    return type(a) is type(b) and a == b


SAMPLES = [(rev, name) for rev in M.REVISIONS for name in expected(rev)]


@pytest.mark.parametrize("rev, name", SAMPLES)
def test_our_decoder_reads_upstream_bytes(rev, name):
    assert same(MsgpackSerializer().from_bytes(golden(rev, name)), expected(rev)[name])


@pytest.mark.parametrize("rev, name", SAMPLES)
def test_our_encoder_writes_upstream_bytes(rev, name):
    assert MsgpackSerializer(rev).to_bytes(expected(rev)[name]) == golden(rev, name)


def golden_actions(rev: str) -> np.ndarray:
    reply = expected(rev)["get_action.reply"]
    parts = reply[0] if isinstance(reply, list) else reply
    return np.concatenate([a[0] for a in parts.values()], axis=1)


def golden_observation() -> Observation:
    frames = {c: Frame(camera=c, pixels=M.image(i)[0, -1], provenance=Provenance.CAMERA, step=0)
              for i, c in enumerate(M.CAMERAS)}
    proprio = np.concatenate([M.state(i, d)[0, -1] for i, d in enumerate(M.STATE.values())])
    return Observation(frames=frames, proprio=proprio.astype(np.float64),
                       instruction=M.INSTRUCTION, step=0, query=0)


# -- our client against a server answering upstream bytes ------------------------------------

class ReplayServer:
    """A REP server answering each endpoint with the golden reply of one revision (unknown
    endpoints with its error reply, N1.5 has no ``reset``); keeps every request's bytes."""

    def __init__(self, rev: str):
        self.rev, self.requests = rev, []
        self.replies = {"ping": golden(rev, "ping.reply"),
                        "get_action": golden(rev, "get_action.reply"),
                        "get_modality_config": golden(rev, "modality_config.reply")}
        if rev != "n1.5":
            self.replies["reset"] = golden(rev, "reset.reply")
        self._ctx = zmq.Context()
        self._sock = self._ctx.socket(zmq.REP)
        self.port = self._sock.bind_to_random_port("tcp://127.0.0.1")
        self._run = True
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self):
        while self._run:
            if not self._sock.poll(50):
                continue
            raw = self._sock.recv()
            self.requests.append(raw)
            endpoint = msgpack.unpackb(raw).get("endpoint", "get_action")
            self._sock.send(self.replies.get(endpoint, golden(self.rev, "error.reply")))

    def of(self, endpoint: str) -> list[bytes]:
        return [r for r in self.requests if msgpack.unpackb(r).get("endpoint") == endpoint]

    def close(self):
        self._run = False
        self._thread.join(5)
        self._sock.close(linger=0)
        self._ctx.term()


@pytest.mark.parametrize("rev", M.REVISIONS)
def test_stock_server_serves_our_client_with_default_config(rev):
    srv = ReplayServer(rev)
    try:
        g = GrootPolicy(port=srv.port, preset="robocasa365", cameras=CAMS, connect_timeout_s=5,
                        timeout_s=5)
        assert (g.api, g.revision) == ("n1.5" if rev == "n1.5" else "n1.6", rev)
        assert g.nested == (rev != "n1.5")  # N1.6's default server takes the nested form
        assert g.layout.language == (M.N15_LANGUAGE if rev == "n1.5" else M.N16_LANGUAGE)
        g.reset(0, M.INSTRUCTION)
        chunk = g.act(golden_observation())
        # what we sent is, byte for byte, what GR00T's own client sends
        assert srv.of("ping")[0] == golden(rev, "ping.request")
        assert srv.of("get_action") == [golden(rev, "get_action.request")]
        assert srv.of("reset") == ([] if rev == "n1.5" else [golden(rev, "reset.request")])
        want = golden_actions(rev)[:g.spec.horizon].astype(np.float64)
        want[:, [6, 11]] = np.where(want[:, [6, 11]] >= 0.5, 1.0, -1.0)  # gripper, mode
        np.testing.assert_array_equal(chunk.actions, want)
        assert chunk.actions.shape == (16, 12)
        g.close()
    finally:
        srv.close()


# -- `mail serve` answering upstream clients' bytes --------------------------------------------

class GoldenPolicy:
    """Returns the golden action chunk; remembers what it was given."""

    def __init__(self, rev: str):
        self.spec = PolicySpec(cameras=CAMS, action_dim=12, horizon=16, proprio_dim=16)
        self.chunk = golden_actions(rev).astype(np.float64)
        self.seen: list[Observation] = []

    def reset(self, seed: int, instruction: str) -> None:
        pass

    def act(self, observation: Observation) -> ActionChunk:
        self.seen.append(observation)
        return ActionChunk(actions=self.chunk)


def ask(port: int, raw: bytes) -> bytes:
    ctx = zmq.Context()
    sock = ctx.socket(zmq.REQ)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(f"tcp://127.0.0.1:{port}")
    try:
        sock.send(raw)
        assert sock.poll(10_000), "no reply within 10 s"
        return sock.recv()
    finally:
        sock.close()
        ctx.term()


@pytest.fixture(params=M.REVISIONS)
def golden_server(request):
    rev = request.param
    policy = GoldenPolicy(rev)
    layout = ROBOCASA365.model_copy(update={
        "language": M.N15_LANGUAGE if rev == "n1.5" else M.N16_LANGUAGE})
    server = serve(policy, "groot", port=0, layout=layout,
                   api="n1.5" if rev == "n1.5" else "n1.6").start()
    yield rev, policy, server.address[1]
    server.close()


def test_mail_serve_answers_upstream_requests_as_upstream_servers(golden_server):
    rev, policy, port = golden_server
    assert ask(port, golden(rev, "ping.request")) == golden(rev, "ping.reply")
    variants = ["get_action.request"] + (["get_action.request.unbatched"] if rev == "n1.5"
                                         else [])
    for variant in variants:
        reply = ask(port, golden(rev, variant))
        want = variant.replace("request", "reply")
        if rev == "n1.5":  # the action map alone: byte-identical, unbatched in → (16, d) out
            assert reply == golden(rev, want), variant
        else:  # [action, info]: the action part identical, raw structure included
            ours, theirs = msgpack.unpackb(reply), msgpack.unpackb(golden(rev, want))
            assert msgpack.packb(ours[0]) == msgpack.packb(theirs[0])
            assert isinstance(ours[1], dict)
        obs = policy.seen[-1]
        assert obs.instruction == M.INSTRUCTION
        np.testing.assert_array_equal(obs.proprio, golden_observation().proprio)
        for c in M.CAMERAS:
            np.testing.assert_array_equal(obs.frames[c].pixels,
                                          golden_observation().frames[c].pixels)
    if rev != "n1.5":
        assert ask(port, golden(rev, "reset.request")) == golden(rev, "reset.reply")


def test_mail_serve_modality_config_reads_as_upstream_clients_read_it(golden_server):
    rev, _, port = golden_server
    raw = ask(port, msgpack.packb({"endpoint": "get_modality_config"}))
    if rev == "n1.5":  # JSON strings with prefixed keys, as N1.5 clients json.loads them
        assert raw == golden(rev, "modality_config.reply")
        return
    # one reply for both N1.6 revisions: a map under both tags, same fields as upstream
    plain = msgpack.unpackb(raw)
    assert all(v[MODALITY_TAG] and v[MODALITY_TAG_MNP] for v in plain.values())
    theirs = msgpack.unpackb(golden(rev, "modality_config.reply"))
    for modality, body in theirs.items():
        want = {**body["as_json"],
                **({"action_configs": None} if modality == "action" else {})}
        assert plain[modality]["as_json"] == want, modality


def test_weights_of_an_upstream_server_come_from_config():
    """Stock servers report no checkpoint; the config names it, so a results store can
    refuse to mix two checkpoints served under one name (PolicySpec.weights)."""
    srv = ReplayServer("n1.6-msgpack-numpy")
    try:
        kw = dict(port=srv.port, preset="robocasa365", cameras=CAMS, connect_timeout_s=5)
        with GrootPolicy(**kw) as g:
            assert g.spec.weights is None
        with GrootPolicy(**kw, weights="nvidia/GR00T-N1.6-3B@robocasa365") as g:
            assert g.spec.weights == "nvidia/GR00T-N1.6-3B@robocasa365"
    finally:
        srv.close()


def test_the_readmes_custom_layout_is_a_valid_config():
    import yaml

    block = (Path(__file__).parents[1] / "README.md").read_text().split("```yaml")[1]
    config = yaml.safe_load(block.split("```")[0])["policy"]["config"]
    c = GrootPolicy.Config(**config)
    assert c.layout.action_dim == 8 and [s.key for s in c.layout.state] == ["arm", "gripper"]


@pytest.mark.parametrize("language", [M.INSTRUCTION, [M.INSTRUCTION], np.array(M.INSTRUCTION),
                                      np.array([M.INSTRUCTION])])
def test_mail_serve_takes_the_language_in_every_form_gr00t_clients_send(language):
    policy = GoldenPolicy("n1.5")
    layout = ROBOCASA365.model_copy(update={"language": M.N15_LANGUAGE})  # the golden's key
    server = serve(policy, "groot", port=0, layout=layout, api="n1.5").start()
    try:
        n15 = MsgpackSerializer("n1.5")
        request = n15.from_bytes(golden("n1.5", "get_action.request.unbatched"))
        request["data"][M.N15_LANGUAGE] = language
        reply = n15.from_bytes(ask(server.address[1], n15.to_bytes(request)))
        assert policy.seen[-1].instruction == M.INSTRUCTION
        assert reply["action.end_effector_position"].shape == (16, 3)
        request["data"][M.N15_LANGUAGE] = np.arange(3)
        reply = n15.from_bytes(ask(server.address[1], n15.to_bytes(request)))
        assert reply["error"] == (f"ValueError: language {M.N15_LANGUAGE!r} must hold a string, "
                                  "got int64 array")
    finally:
        server.close()
