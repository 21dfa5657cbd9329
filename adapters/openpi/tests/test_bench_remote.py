"""The bar: an arm run in-process and through `mail serve` + the openpi adapter gives
identical outcomes, rollout by rollout (healthy, T_healthy, the nine cells, actions)."""

import numpy as np
import pytest

from mail_probe import (bench_outcomes, embedded_in_process_and_remote,
                        embedded_unavailable, killed_server_run)
from mail_sdk import make_policy
from mail_sdk.serving import serve

ROUTES = {"wrist": {"predictor": {"name": "toy-hold"},
                    "gate": {"name": "toy-age", "config": {"max_age": 24}}}}


def test_toy_suite_arm_in_process_and_over_openpi_is_identical(tmp_path):
    server = serve(make_policy("toy-servo"), "openpi", port=0, name="toy-servo").start()
    try:
        remote = {"name": "openpi", "config": {"port": server.address[1]}}
        summary, out = bench_outcomes({"arms": [
            {"name": "local", "policy": {"name": "toy-servo"}, "routes": ROUTES},
            {"name": "remote", "policy": remote, "routes": ROUTES}]}, tmp_path)
    finally:
        server.close()
    local, rem = out["local"], out["remote"]
    assert set(local) == set(rem) and len(local) == 3 * 10  # 3 healthy + 27 fault rollouts
    assert not summary.errored
    for key in local:
        assert local[key][0] == rem[key][0], key  # status, success, steps, T_healthy, T_f
        assert np.array_equal(local[key][1], rem[key][1]), key  # every executed action
    successes = [v[0][1] for v in local.values()]
    assert any(successes) and not all(successes)  # camera loss matters: the test can fail


def test_server_killed_mid_run_errors_those_rollouts_and_the_run_goes_on(tmp_path):
    """Rollouts after the kill are recorded as errored with the cause; the run finishes."""
    records, summary = killed_server_run("openpi", tmp_path, {"connect_timeout_s": 0.5})
    assert [r.status for r in records] == ["ok", "ok", "errored", "errored"]
    assert all("cannot reach openpi server" in r.error for r in records[2:]), records[2].error
    assert len(summary.errored) == 2


@pytest.mark.slow
@pytest.mark.skipif(bool(embedded_unavailable()), reason=embedded_unavailable() or "ready")
def test_embedded_suite_arm_in_process_and_over_openpi_is_identical(tmp_path):
    """Healthy rollouts of the first embedded task, reference policy (random init)."""
    out = embedded_in_process_and_remote("openpi", tmp_path)
    assert set(out["local"]) == set(out["remote"]) and out["local"]
    assert all(f[0] == "ok" and len(a) for f, a in out["local"].values()), out["local"]
    for key, (fields, actions) in out["local"].items():
        assert fields == out["remote"][key][0], key
        assert np.array_equal(actions, out["remote"][key][1]), key


def test_two_worker_processes_on_one_server_match_in_process(tmp_path):
    """`mail run`'s default path: a process pool whose workers share one `mail serve`."""
    server = serve(make_policy("toy-servo"), "openpi", port=0, name="toy-servo",
                   factory=lambda: make_policy("toy-servo"), sessions=2).start()
    try:
        remote = {"name": "openpi", "config": {"port": server.address[1]}}
        _, local = bench_outcomes({"arms": [{"name": "a", "policy": {"name": "toy-servo"}}]},
                                  tmp_path / "local")
        summary, rem = bench_outcomes({"arms": [{"name": "a", "policy": remote}]},
                                      tmp_path / "remote", workers=2)
    finally:
        server.close()
    assert not summary.errored and len(rem["a"]) == 30
    assert server.served.instances == 2  # both workers were served, each by its own instance
    for key, (fields, actions) in local["a"].items():
        assert rem["a"][key][0] == fields, key
        assert np.array_equal(rem["a"][key][1], actions), key
