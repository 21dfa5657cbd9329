"""openpi key layouts against openpi's own serving code: the ``openpi-server`` package's
WebsocketPolicyServer (PyPI) serving policies that read exactly the keys openpi's robot
Inputs transforms read (LiberoInputs, DroidInputs, AlohaInputs), and ``openpi-client``'s
WebsocketClientPolicy and image_tools driving ``mail serve``."""

import re
import threading
import time

import numpy as np
import pytest

from mail_probe import free_port
from mail_sdk import ActionChunk, CameraSpec, Frame, Observation, PolicySpec, Provenance, Role
from mail_sdk.serving import RemotePolicyError, serve
from mail_openpi.client import OpenPIPolicy
from mail_openpi.keys import PRESETS, OpenPIKeys

openpi_server = pytest.importorskip("openpi_server", reason="pip install openpi-server==0.1.0")
from openpi_client import base_policy, image_tools  # noqa: E402
from openpi_client.websocket_client_policy import WebsocketClientPolicy  # noqa: E402


def parse_image(image) -> np.ndarray:
    """What openpi's Droid/Aloha Inputs do to an image: float → uint8(255 x), CHW → HWC."""
    image = np.asarray(image)
    if np.issubdtype(image.dtype, np.floating):
        image = (255 * image).astype(np.uint8)
    return image.transpose(1, 2, 0) if image.shape[0] == 3 else image


class InputsLike(base_policy.BasePolicy):
    """A policy reading a request as openpi's ``<robot>Inputs`` transform does; its chunk
    encodes the state so the client's assembly can be checked."""

    def __init__(self, read, horizon: int, action_dim: int):
        self.read, self.horizon, self.action_dim, self.seen = read, horizon, action_dim, []

    def infer(self, obs: dict) -> dict:
        images, state = self.read(obs)
        self.seen.append((images, state, obs["prompt"]))
        grid = np.arange(self.horizon * self.action_dim).reshape(self.horizon, self.action_dim)
        return {"actions": grid * 1e-3 + float(np.sum(state))}


def read_libero(obs):  # LiberoInputs
    return ({"base_0_rgb": parse_image(obs["observation/image"]),
             "left_wrist_0_rgb": parse_image(obs["observation/wrist_image"])},
            np.asarray(obs["observation/state"]))


def read_droid(obs):  # DroidInputs
    state = np.concatenate([obs["observation/joint_position"], obs["observation/gripper_position"]])
    return ({"base_0_rgb": parse_image(obs["observation/exterior_image_1_left"]),
             "wrist_0_rgb": parse_image(obs["observation/wrist_image_left"])}, state)


def read_aloha(obs):  # AlohaInputs (_decode_aloha: every image is (3, H, W))
    images = {name: np.asarray(img).transpose(1, 2, 0) for name, img in obs["images"].items()}
    assert set(images) == {"cam_high", "cam_low", "cam_left_wrist", "cam_right_wrist"}
    return images, np.asarray(obs["state"])


# preset → (reader, server chunk (H, D), request image key of each camera, by the reader)
SERVERS = {"libero": (read_libero, (10, 7), {"agentview": "base_0_rgb",
                                             "robot0_eye_in_hand": "left_wrist_0_rgb"}),
           "droid": (read_droid, (10, 8), {"exterior_image_1_left": "base_0_rgb",
                                           "wrist_image_left": "wrist_0_rgb"}),
           "aloha": (read_aloha, (50, 14), {n: n for n in ("cam_high", "cam_low",
                                                           "cam_left_wrist",
                                                           "cam_right_wrist")})}


def start_openpi_server(policy) -> int:
    """openpi-server's WebsocketPolicyServer in a daemon thread (it has no stop call)."""
    port = free_port()
    server = openpi_server.WebsocketPolicyServer(policy, host="127.0.0.1", port=port,
                                                 metadata={"robot": "upstream"})
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return port


def observation(cameras, proprio_dim: int, seed: int = 0) -> Observation:
    rng = np.random.default_rng(seed)
    frames = {c.name: Frame(camera=c.name, provenance=Provenance.CAMERA, step=0,
                            pixels=rng.integers(0, 256, c.shape, dtype=np.uint8))
              for c in cameras}
    return Observation(frames=frames, proprio=rng.normal(size=proprio_dim),
                       instruction="fold the towel", step=0, query=0)


@pytest.mark.parametrize("preset", sorted(SERVERS))
def test_openpi_server_is_reachable_through_its_preset(preset):
    read, (h, d), slots = SERVERS[preset]
    policy = InputsLike(read, h, d)
    port = start_openpi_server(policy)
    pi = OpenPIPolicy(port=port, preset=preset, connect_timeout_s=10, timeout_s=10)
    p = PRESETS[preset]
    assert pi.spec.cameras == p["cameras"] and pi.spec.action_dim == d
    assert pi.spec.horizon == p["replan_steps"]
    obs = observation(p["cameras"], p["state_dim"])
    pi.reset(0, obs.instruction)
    chunk = pi.act(obs)
    images, state, prompt = policy.seen[-1]
    assert prompt == "fold the towel"
    np.testing.assert_array_equal(state, obs.proprio)  # DROID: joints + gripper, in order
    for cam, slot in slots.items():  # what openpi's own example clients send: 224² padded
        want = image_tools.convert_to_uint8(image_tools.resize_with_pad(
            obs.frames[cam].pixels, 224, 224))
        np.testing.assert_array_equal(images[slot], want, err_msg=cam)
    grid = np.arange(h * d).reshape(h, d) * 1e-3 + obs.proprio.sum()
    np.testing.assert_allclose(chunk.actions, grid[:p["replan_steps"]])
    pi.close()


def test_droid_state_from_the_envs_joint_positions():
    """DROID's server wants joint positions (7) + gripper (1): the arm names the env's proprio
    parts (issue 20) and picks 8 of them; the spec carries the parts, so the engine assembles
    them (and checks them against the env) before every query."""
    read, (h, d), _ = SERVERS["droid"]
    policy = InputsLike(read, h, d)
    pi = OpenPIPolicy(port=start_openpi_server(policy), preset="droid", connect_timeout_s=10,
                      proprio_parts=["joint_pos", "gripper_qpos"],
                      state_indices=list(range(8)))
    assert pi.spec.proprio_parts == ("joint_pos", "gripper_qpos")
    assert pi.spec.proprio_dim is None  # 9 parts' entries, 8 of them sent
    obs = observation(PRESETS["droid"]["cameras"], 9)
    pi.reset(0, obs.instruction)
    pi.act(obs)
    np.testing.assert_array_equal(policy.seen[-1][1], obs.proprio[:8])
    pi.close()


def test_a_preset_of_your_own_in_config():
    """The documented way to add a layout: preset custom with the fields (here DROID's
    layout under other names, with a nested image path and a 3-key state)."""
    keys = OpenPIKeys.model_validate({
        "images": {"front": ["cams", "front"]},
        "state": [{"key": "arm", "start": 0, "stop": 6}, {"key": ["grip", "pos"], "start": 6,
                                                          "stop": 7},
                  {"key": "base", "start": 7, "stop": 9}]})

    def read(obs):
        return ({"front": obs["cams"]["front"]},
                np.concatenate([obs["arm"], obs["grip"]["pos"], obs["base"]]))

    policy = InputsLike(read, 12, 9)
    port = start_openpi_server(policy)
    cam = CameraSpec(name="front", role=Role.THIRD_PERSON, height=48, width=64)
    pi = OpenPIPolicy(port=port, preset="custom", cameras=[cam], keys=keys, action_dim=9,
                      action_horizon=12, replan_steps=4, weights="sha256:abc",
                      connect_timeout_s=10)
    assert pi.spec.weights == "sha256:abc"
    obs = observation((cam,), 9)
    chunk = pi.act(obs)
    images, state, _ = policy.seen[-1]
    np.testing.assert_array_equal(state, obs.proprio)
    np.testing.assert_array_equal(images["front"], obs.frames["front"].pixels)
    assert chunk.actions.shape == (4, 9)


# -- `mail serve` takes what openpi's own clients send ----------------------------------------

class Flat:
    """Records observations; a chunk of zeros."""

    def __init__(self, cameras, proprio_dim):
        self.spec = PolicySpec(cameras=cameras, action_dim=14, horizon=10,
                               proprio_dim=proprio_dim, weights="sha256:flat")
        self.seen = []

    def reset(self, seed, instruction):
        pass

    def act(self, observation):
        self.seen.append(observation)
        return ActionChunk(actions=np.zeros((10, 14)))


@pytest.mark.parametrize("form", ["uint8 HWC", "float CHW"])
def test_mail_serve_accepts_resized_float_channel_first_images(form):
    """An ALOHA-keyed `mail serve` driven by openpi-client: images resized with openpi's
    resize_with_pad to 224², sent uint8 (H, W, 3) or float [0, 1] (3, H, W), reach the
    policy as uint8 frames of its declared (non-square) size, padding removed."""
    cams = tuple(CameraSpec(name=n, role=Role.WRIST if "wrist" in n else Role.THIRD_PERSON,
                            height=48, width=64)
                 for n in ("cam_high", "cam_low", "cam_left_wrist", "cam_right_wrist"))
    policy = Flat(cams, 14)
    server = serve(policy, "openpi", port=0, keys="aloha").start()
    try:
        client = WebsocketClientPolicy(host="127.0.0.1", port=server.address[1])
        assert client.get_server_metadata()["mail_sdk"]["spec"]["weights"] == "sha256:flat"
        shade = {c.name: 40 * i + 30 for i, c in enumerate(cams)}
        images = {}
        for c in cams:
            img = image_tools.resize_with_pad(np.full(c.shape, shade[c.name], np.uint8), 224,
                                              224)
            assert img[0].max() == 0  # letterboxed: black bars top and bottom
            images[c.name] = (img if form == "uint8 HWC"
                              else img.transpose(2, 0, 1).astype(np.float32) / 255.0)
        out = client.infer({"images": images, "state": np.arange(14.0), "prompt": "wipe"})
        assert out["actions"].shape == (10, 14)
        obs = policy.seen[-1]
        np.testing.assert_array_equal(obs.proprio, np.arange(14.0))
        for c in cams:
            px = obs.frames[c.name].pixels
            assert px.dtype == np.uint8 and px.shape == (48, 64, 3)
            assert np.abs(px.astype(int) - shade[c.name]).max() <= 1, c.name  # no black bars
    finally:
        server.close()


def test_mail_serve_weights_reach_the_client_spec_and_a_conflict_is_refused():
    cams = (CameraSpec(name="agentview", role=Role.THIRD_PERSON, height=24, width=32),)
    server = serve(Flat(cams, 14), "openpi", port=0).start()
    try:
        pi = OpenPIPolicy(port=server.address[1], connect_timeout_s=5)
        assert pi.spec.weights == "sha256:flat"
        pi.close()
        with pytest.raises(ValueError, match="serves weights 'sha256:flat'.*'sha256:other'"):
            OpenPIPolicy(port=server.address[1], weights="sha256:other", connect_timeout_s=5)
    finally:
        server.close()


# -- timeouts and sizes -------------------------------------------------------------------------

class Busy(base_policy.BasePolicy):
    """Inference longer than the client waits. openpi-server runs ``infer`` inside its event
    loop, so while it runs nothing else (a closing handshake included) is answered."""

    def infer(self, obs: dict) -> dict:
        time.sleep(4)
        return {"actions": np.zeros((4, 2))}


def test_a_timeout_errors_when_it_says_not_a_close_timeout_later():
    """A 3 s timeout fails at 3 s, not at 4 s: the abandoned connection is dropped, not
    closed with a handshake the busy server cannot answer."""
    port = start_openpi_server(Busy())
    cam = CameraSpec(name="front", role=Role.THIRD_PERSON, height=8, width=8)
    pi = OpenPIPolicy(port=port, preset="custom", cameras=[cam],
                      keys=OpenPIKeys(images={"front": "image"}), action_dim=2,
                      action_horizon=4, timeout_s=3.0, retries=0, connect_timeout_s=10)
    t0 = time.monotonic()
    with pytest.raises(RemotePolicyError, match="no reply within 3s"):
        pi.act(observation((cam,), 3))
    assert 3.0 <= time.monotonic() - t0 < 3.4


def test_a_frame_declaring_500_mb_is_refused_from_its_header():
    import socket
    import struct

    from mail_probe import ProbePolicy
    from mail_sdk.serving import message_limit

    server = serve(ProbePolicy(), "openpi", port=0).start()
    try:
        assert server.max_message_bytes == message_limit(ProbePolicy().spec, pixel_bytes=8,
                                                         min_side=224) < 16 << 20
        port = server.address[1]
        s = socket.create_connection(("127.0.0.1", port), timeout=5)
        s.sendall(f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                  "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                  "Sec-WebSocket-Version: 13\r\n\r\n".encode())
        got = s.recv(4096)
        assert got.startswith(b"HTTP/1.1 101")
        # FIN + binary, masked, 64-bit length 500 MB, mask key; then 1 MiB of it
        s.sendall(b"\x82\xff" + struct.pack(">Q", 500_000_000) + b"\0\0\0\0" + bytes(1 << 20))
        # refused from the header: close frame 1009 (message too big), the payload never
        # assembled (websockets discards what still arrives)
        close_1009 = re.compile(rb"\x88[\x02-\x7d]\x03\xf1")  # server frames are unmasked
        deadline = time.monotonic() + 5
        while not close_1009.search(got) and time.monotonic() < deadline:
            got += s.recv(4096)
        assert close_1009.search(got), got[-80:]
        s.close()
        ok = OpenPIPolicy(port=port, connect_timeout_s=5)  # and the next client is served
        ok.close()
    finally:
        server.close()


def test_the_tutorials_custom_layout_is_a_valid_config():
    """docs/tutorial-1-policy.md §8 shows how to add a layout; it must stay valid."""
    from pathlib import Path

    import yaml

    page = (Path(__file__).parents[3] / "docs" / "tutorial-1-policy.md").read_text()
    block = page.split("## 8.")[1].split("```yaml")[1].split("```")[0]
    config = yaml.safe_load(block)["arms"][0]["policy"]["config"]
    c = OpenPIPolicy.Config(**config)
    assert c.keys.images["hand"] == ("observation", "images", "hand")
    assert [(s.key, s.start, s.stop) for s in c.keys.state] == [
        ("observation/arm_joints", 0, 7), ("observation/gripper", 7, 8)]


def test_mail_serve_with_droid_keys_takes_openpis_droid_example_request():
    """What openpi's DROID client sends (make_droid_example's keys: two 224² images, joint
    and gripper positions) drives a `mail serve --option keys=droid` policy unchanged."""
    cams = (CameraSpec(name="exterior_image_1_left", role=Role.THIRD_PERSON, height=90,
                       width=160),
            CameraSpec(name="wrist_image_left", role=Role.WRIST, height=90, width=160))
    policy = Flat(cams, 8)
    server = serve(policy, "openpi", port=0, keys="droid").start()
    try:
        client = WebsocketClientPolicy(host="127.0.0.1", port=server.address[1])
        rng = np.random.default_rng(3)
        ramp = np.add.outer(np.arange(90), np.arange(160))  # smooth: resampling keeps it
        frames = {c.name: np.repeat((ramp + 10 * i)[..., None] % 256, 3, 2).astype(np.uint8)
                  for i, c in enumerate(cams)}
        request = {f"observation/{n}": image_tools.resize_with_pad(f, 224, 224)
                   for n, f in frames.items()}
        request.update({"observation/joint_position": rng.random(7),
                        "observation/gripper_position": rng.random(1), "prompt": "do something"})
        client.infer(request)
        obs = policy.seen[-1]
        np.testing.assert_array_equal(obs.proprio, np.concatenate(
            [request["observation/joint_position"], request["observation/gripper_position"]]))
        for c in cams:  # back at the declared size, close to the frame the client resized
            px = obs.frames[c.name].pixels
            assert px.shape == (90, 160, 3)
            assert np.abs(px.astype(int) - frames[c.name]).mean() < 2, c.name
        assert obs.instruction == "do something"
    finally:
        server.close()
