"""The shipped checkpoints are what their records say, fit the size budget, and mask (eq. 11)."""

import json

import pytest

torch = pytest.importorskip("torch")

from mail_sdk import make_policy  # noqa: E402
from mail_sdk.check import check_mask_invariance, check_policy  # noqa: E402
from mail_reference import CHECKPOINT_DIR, SHIPPED  # noqa: E402
from mail_reference.train import weights_digest  # noqa: E402


def test_shipped_checkpoints_match_their_records(manager):
    total = 0
    recs = {}
    for name in SHIPPED:
        pt, js = CHECKPOINT_DIR / f"{name}.pt", CHECKPOINT_DIR / f"{name}.json"
        total += pt.stat().st_size
        rec = recs[name] = json.loads(js.read_text())
        policy = make_policy("reference", checkpoint=name)
        assert weights_digest(policy.model) == rec["weights_digest"], name
        assert rec["stage"] == name and rec["command"].startswith("mail train")
        assert all(len(d["sha256"]) == 64 and d["recorded"]["command"] for d in rec["demos"])
        assert "seed" in rec["train_config"]
        assert all(r.ok for r in check_policy(policy)), name
        check_mask_invariance(policy)
    assert total <= 25 * 2 ** 20  # issue: ≤ 25 MB together
    # The matched control: both fine-tunes start from base with identical settings but C.
    for ft in ("clean-ft", "mvft"):
        assert recs[ft]["init_weights_digest"] == recs["base"]["weights_digest"]
    a, b = dict(recs["clean-ft"]["train_config"]), dict(recs["mvft"]["train_config"])
    assert a.pop("stage") == "clean-ft" and b.pop("stage") == "mvft"
    assert a == b and recs["clean-ft"]["demos"] == recs["mvft"]["demos"]
    assert recs["clean-ft"]["masked_fraction"] == 0.0 < recs["mvft"]["masked_fraction"]
