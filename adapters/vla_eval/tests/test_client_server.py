"""VlaEvalPolicy against the `vla-eval` package's own model-server code (PyPI vla-eval 0.8.0:
``serve_async`` + ``PredictModelServer``) serving a stand-in model, on loopback."""

import subprocess
import sys

import numpy as np
import pytest
import yaml

pytest.importorskip("vla_eval.model_servers.serve",
                    reason="vla-eval is not installed: pip install --no-deps vla-eval==0.8.0 "
                           "'anyio>=4'")

from anyio.from_thread import start_blocking_portal  # noqa: E402
from vla_eval.model_servers.predict import PredictModelServer  # noqa: E402
from vla_eval.model_servers.serve import serve_async  # noqa: E402

from mail_sdk import CameraSpec, PluginError, Role, make_policy  # noqa: E402
from mail_sdk.check import check_policy, make_observation  # noqa: E402
from mail_sdk.serving import RemotePolicyError  # noqa: E402

CAMERAS = [CameraSpec(name="front", role=Role.THIRD_PERSON, height=32, width=32),
           CameraSpec(name="hand", role=Role.WRIST, height=32, width=32)]
H, D = 10, 7


class StandIn(PredictModelServer):
    """Reads ``obs["images"]`` by position, as vla-eval's pi0 / OFT / GR00T servers do; the
    chunk is a function of what it read, so a test sees every byte that reached it."""

    def __init__(self, chunk_size=None, fail=False):
        super().__init__(chunk_size=chunk_size)
        self.calls, self.episodes, self.fail = [], [], fail

    def predict(self, obs, ctx):
        if self.fail:
            raise RuntimeError("model exploded")
        self.calls.append(obs)
        imgs = list(obs["images"].values())
        means = [float(np.mean(i)) / 255 for i in imgs] + [0.0] * (2 - len(imgs))
        state = np.asarray(obs["state"], np.float64)
        t = np.arange(H)[:, None] * 0.01
        cols = [means[0], means[1], state[0], state[1], len(imgs), ctx.step, 0.5]
        return {"actions": np.asarray(cols)[None, :] + t}

    async def on_episode_start(self, config, ctx):
        self.episodes.append(config)
        await super().on_episode_start(config, ctx)


@pytest.fixture
def serve():
    """Start vla-eval's own server for a model on a free loopback port; yields a starter."""
    with start_blocking_portal() as portal:
        futures = []

        def start(model):
            future, port = portal.start_task(serve_async, model, "127.0.0.1", 0)
            futures.append(future)
            return port

        yield start
        for f in futures:
            f.cancel()


def client(port, **over):
    return make_policy("vla-eval", port=port, cameras=CAMERAS, action_dim=D,
                       horizon=over.pop("horizon", 8), **over)


def test_a_vla_eval_server_passes_mail_check_policy(serve):
    p = client(serve(StandIn()))
    try:
        results = check_policy(p)
    finally:
        p.close()
    assert all(r.ok for r in results), [(r.name, r.message) for r in results if not r.ok]
    assert p.server["model_server"] == "StandIn" and p.server["protocol_version"] == 1


def test_mail_check_policy_cli_passes_against_the_server(serve, tmp_path):
    port = serve(StandIn())
    cfg = tmp_path / "vla-eval.yaml"
    cfg.write_text(yaml.safe_dump({"port": port, "action_dim": D, "horizon": 8, "cameras": [
        c.model_dump(mode="json") for c in CAMERAS]}))
    r = subprocess.run([sys.executable, "-m", "mail_sdk.cli", "check", "policy", "vla-eval",
                        "--config", str(cfg)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "policy 'vla-eval': all checks passed" in r.stdout and "FAIL" not in r.stdout, r.stdout


def test_whole_chunk_arrives_and_the_episode_carries_task_and_seed(serve):
    model = StandIn()
    p = client(serve(model), task={"suite": "embedded"})
    p.reset(7, "lift the red cube")
    o = make_observation(CAMERAS, 9, seed=3)
    a = p.act(o).actions
    assert a.shape == (8, D)
    front, hand = (o.frames[c.name].pixels for c in CAMERAS)
    np.testing.assert_allclose(a[0, :4], [front.mean() / 255, hand.mean() / 255,
                                          o.proprio[0], o.proprio[1]], rtol=1e-6)
    np.testing.assert_allclose(np.diff(a[:, 0]), 0.01, rtol=1e-4)  # the chunk, in order
    assert model.episodes[-1]["task"] == {"description": "lift the red cube", "seed": 7,
                                          "suite": "embedded"}
    assert model.calls[-1]["task_description"] == o.instruction
    p.close()


def test_a_buffering_server_is_drained_so_each_query_is_a_fresh_model_call(serve):
    """A server with chunk_size answers one action per observation; server_chunk collects
    the whole chunk, so the query after (T_f's included) runs the model on its own
    observation — the chunk discard of §3.2 — and the chunk equals an unbuffered server's."""
    raw, buffered = StandIn(), StandIn(chunk_size=H)
    plain = client(serve(raw))
    p = client(serve(buffered), server_chunk=H)
    for q in range(3):
        o = make_observation(CAMERAS, 9, seed=10 + q, query=q)
        for c in (plain, p):
            c.reset(0, "lift") if q == 0 else None
        want, got = plain.act(o).actions, p.act(o).actions
        np.testing.assert_allclose(got[:, :4], want[:, :4], rtol=1e-6)
        assert len(buffered.calls) == q + 1  # one model call per query, never a stale chunk
    with pytest.raises(PluginError, match="horizon=12 exceeds server_chunk=10"):
        client(1, horizon=12, server_chunk=H)
    plain.close()
    p.close()


def test_missing_camera_keeps_its_slot_as_a_zero_image_or_is_omitted(serve):
    model = StandIn()
    port = serve(model)
    o = make_observation(CAMERAS, 9, seed=5, missing={"front"})
    zero = client(port)
    zero.reset(0, "lift")
    a = zero.act(o).actions
    sent = model.calls[-1]["images"]
    assert list(sent) == ["front", "hand"] and not sent["front"].any()
    assert a[0, 0] == 0 and a[0, 4] == 2  # slot 0 is the zero image, the wrist stays slot 1
    omit = client(port, missing="omit", supports_masks=True)
    omit.reset(0, "lift")
    omit.act(o)
    assert list(model.calls[-1]["images"]) == ["hand"]
    with pytest.raises(PluginError, match="supports_masks needs missing: omit"):
        client(port, supports_masks=True)
    zero.close()
    omit.close()


def test_server_errors_and_absent_servers_are_one_clear_error(serve):
    p = client(serve(StandIn(fail=True)))
    p.reset(0, "lift")
    with pytest.raises(RemotePolicyError, match="observation_failed: RuntimeError: model "
                       "exploded"):
        p.act(make_observation(CAMERAS, 9))
    p.close()
    with pytest.raises(PluginError, match=r"cannot reach vla-eval model server "
                       r"ws://127.0.0.1:1 within 0.3s"):
        client(1, connect_timeout_s=0.3)


@pytest.mark.slow
def test_the_example_arms_file_runs_lift_against_a_vla_eval_server(serve, tmp_path):
    pytest.importorskip("robosuite")
    from pathlib import Path

    from mail_sdk.arms import parse_arms
    from mail_sdk.bench.protocol import BenchConfig, run_bench
    from mail_sdk.bench.store import ResultsStore

    example = Path(__file__).resolve().parents[3] / "examples/arms/vla-eval.yaml"
    data = yaml.safe_load(example.read_text())
    config = data["arms"][0]["policy"]["config"]
    model = StandIn(chunk_size=config["server_chunk"])
    config["port"] = serve(model)
    with ResultsStore(tmp_path / "results.sqlite") as store:
        summary = run_bench(parse_arms(data), store, BenchConfig(
            suite="embedded", tasks=("Lift",), scenes=1, workers=0))
        records = list(store.rollouts())
    assert not summary.errored and [r.status for r in records] == ["ok"], records
    assert len(model.calls) == records[0].steps // 8 + (records[0].steps % 8 > 0)
    assert {len(c["images"]) for c in model.calls} == {2}  # one model call per query
