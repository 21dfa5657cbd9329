"""The bar: an arm run in-process and through `mail serve` + the GR00T adapter gives
identical outcomes, rollout by rollout (healthy, T_healthy, the nine cells, actions)."""

import numpy as np
import pytest

from mail_probe import (bench_outcomes, embedded_in_process_and_remote,
                        embedded_unavailable, killed_server_run)
from mail_sdk import make_policy
from mail_sdk.serving import serve

ROUTES = {"wrist": {"predictor": {"name": "toy-hold"},
                    "gate": {"name": "toy-age", "config": {"max_age": 24}}}}


@pytest.mark.parametrize("api, fmt", [("n1.6", "nested"), ("n1.5", "flat")])
def test_toy_suite_arm_in_process_and_over_groot_is_identical(tmp_path, api, fmt):
    server = serve(make_policy("toy-servo"), "groot", port=0, name="toy-servo").start()
    try:
        remote = {"name": "groot", "config": {"port": server.address[1], "api": api,
                                              "observation_format": fmt}}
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
    records, summary = killed_server_run(
        "groot", tmp_path, {"timeout_s": 0.5, "retries": 0, "connect_timeout_s": 0.5})
    assert [r.status for r in records] == ["ok", "ok", "errored", "errored"]
    assert all("no reply within 0.5s" in r.error for r in records[2:])
    assert len(summary.errored) == 2


@pytest.mark.slow
@pytest.mark.skipif(bool(embedded_unavailable()), reason=embedded_unavailable() or "ready")
def test_embedded_suite_arm_in_process_and_over_groot_is_identical(tmp_path):
    """Healthy rollouts of the first embedded task, reference policy (random init)."""
    out = embedded_in_process_and_remote("groot", tmp_path)
    assert set(out["local"]) == set(out["remote"]) and out["local"]
    assert all(f[0] == "ok" and len(a) for f, a in out["local"].values()), out["local"]
    for key, (fields, actions) in out["local"].items():
        assert fields == out["remote"][key][0], key
        assert np.array_equal(actions, out["remote"][key][1]), key
