"""Ray at scale on a real two-node cluster started here with two `ray start` (issue 19 §3):
every arm's policy and the world-model predictor run on a GPU host placed with ``num_gpus``
(the nodes declare logical GPUs: this machine has none), rollout workers ask for no GPU and
see none, weights are loaded once per host, the driver's environment reaches workers of a
cluster it did not start — and the outcomes are those of a run in one process, bit for bit
(the benchmark is paired, §3.2)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from mail_sdk import CELLS
from mail_sdk.arms import load_arms
from mail_sdk.bench.execution import GpuPlacement, RayExecutor
from mail_sdk.bench.protocol import BenchConfig, run_bench
from mail_sdk.bench.store import ResultsStore

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster():
    """A head node and a second node, each with 1 CPU and 1 (logical) GPU, started the way a
    user starts a cluster; stopped by killing exactly its processes (never `ray stop`, which
    would stop every Ray cluster of this user on the machine)."""
    pytest.importorskip("ray")
    ray_bin = str(Path(sys.executable).with_name("ray"))
    tmp = tempfile.mkdtemp(prefix="mr-")  # short: Ray's socket paths stay under 107 bytes
    port = _free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("MAIL_")}
    env["RAY_AUTH_MODE"] = "disabled"
    common = ["--num-cpus=1", "--num-gpus=1", "--disable-usage-stats"]
    try:
        for args in (["--head", f"--port={port}", "--include-dashboard=false",
                      f"--temp-dir={tmp}"], [f"--address=127.0.0.1:{port}"]):
            subprocess.run([ray_bin, "start", *args, *common], env=env, check=True,
                           capture_output=True, timeout=180)
        yield f"127.0.0.1:{port}"
    finally:
        for sig, pause in ((signal.SIGTERM, 3), (signal.SIGKILL, 1)):
            subprocess.run(["pkill", f"-{sig.value}", "-f", tmp], check=False)
            time.sleep(pause)


def test_gpu_hosts_on_a_two_node_cluster(cluster, manager, store_contents, tmp_path,
                                         monkeypatch):
    pytest.importorskip("torch")
    if "embedded" not in manager.registry("suites"):
        pytest.skip("the embedded suite is not registered (mail plugins)")
    arms = [a for a in load_arms(ROOT / "examples/arms/embedded.yaml") if a.name == "MINT"]
    cfg = dict(suite="embedded", tasks=("Lift",), scenes=1, cells=CELLS)
    with ResultsStore(tmp_path / "one.sqlite") as st:
        run_bench(arms, st, BenchConfig(workers=0, **cfg), manager=manager)
    one = store_contents(tmp_path / "one.sqlite")
    if not any(r[8] for r in one if r[3] == "H"):  # status ok and success of the healthy
        pytest.skip("the healthy MINT rollout of Lift scene 0 failed: no fault rollouts")

    tap = tmp_path / "tap.jsonl"  # set here, in the driver only: the cluster never saw it
    monkeypatch.setenv("MAIL_TAP", str(tap))
    gpu = GpuPlacement(gpus=1, hosts=1, predictors=("tiny-world-model",))
    ex = RayExecutor(2, address=cluster, plugins=manager.plugin_set(), gpu=gpu)
    try:
        with ResultsStore(tmp_path / "ray.sqlite") as st:
            run_bench(arms, st, BenchConfig(backend="ray", workers=2, address=cluster, gpu=gpu,
                                            **cfg), manager=manager, executor=ex)
        where = ex.placement()
    finally:
        ex.shutdown()
    assert store_contents(tmp_path / "ray.sqlite") == one  # outcomes, actions, digests

    workers, (host,) = where["workers"], where["hosts"]
    assert len({w["node"] for w in workers}) == 2  # one rollout worker on each node
    assert all(w["gpus"] == [] and w["cuda_visible_devices"] == "" for w in workers)
    assert host["gpus"] == ["0"] and host["cuda_visible_devices"] == "0"
    # one policy and one world model per rollout worker, their weights loaded once per host
    assert host["instances"] == 4 and host["shared"] == 2
    # the driver's MAIL_TAP reached workers on both nodes (forwarded, not inherited)
    rows = [json.loads(line) for line in tap.read_text().splitlines()]
    with ResultsStore(tmp_path / "ray.sqlite", readonly=True) as st:  # a fork skips the
        asked = sum(r.stats["queries"] - r.stats.get("fork", {}).get("queries", 0)  # prefix's
                    for r in st.rollouts())  # queries: the policy was not asked those again
    assert len(rows) == asked and {r["rollout"].split("/")[1] for r in rows} == {"Lift"}


def test_placement_is_checked_against_the_cluster(cluster):
    with pytest.raises(RuntimeError, match=r"2 GPU host\(s\) of 1.5 GPU\(s\) need 3 GPUs; "
                                           r"the cluster has 2"):
        RayExecutor(1, address=cluster, gpu=GpuPlacement(gpus=1.5, hosts=2))
