"""A tap of what a policy adapter receives: one JSON line per query.

``mail check`` verifies names, roles and sizes, but two cameras of the same role swapped pass
every check — the adapter gets a frame of the right shape under each name. The tap records,
for every observation handed to the policy, each camera's name, the env camera that produced
it (``source``: differs under an arm's per-task ``cameras:`` mapping), its availability and
provenance, its shape and dtype and a digest of its pixels, plus the proprio (shape, values
digest) and the instruction. Turn it on for a run with an environment variable (inherited by
every worker)::

    MAIL_TAP=runs/tap.jsonl mail run ARMS.yaml --tasks Lift --scenes 1

and compare: a digest equals ``tap.digest(env.render([name])[name])`` of the camera you meant.
"""

from __future__ import annotations

import json
import os
from typing import Any, Mapping

import numpy as np

__all__ = ["ENV", "digest", "observation_record", "TappedPolicy", "tap_from_env"]

ENV = "MAIL_TAP"
"""Environment variable naming the JSONL file the tap appends to."""


def digest(a: Any) -> str:
    """The engine's content hash of an array (dtype, shape and bytes): the audit's digest."""
    from .bench.engine import digest as engine_digest  # engine imports this module

    return engine_digest(a)


def observation_record(obs, sources: Mapping[str, str] | None = None,
                       context: Mapping[str, Any] | None = None) -> dict:
    """What one observation shows a policy, as a JSON-able dict (no pixels)."""
    sources = sources or {}
    cams = {}
    for name, f in obs.frames.items():
        px = None if f.pixels is None else np.asarray(f.pixels)
        cams[name] = {"source": sources.get(name, name), "available": bool(f.available),
                      "provenance": f.provenance.value,
                      "shape": None if px is None else list(px.shape),
                      "dtype": None if px is None else px.dtype.str,
                      "digest": None if px is None else digest(px)}
    p = np.asarray(obs.proprio)
    return {**dict(context or {}), "query": obs.query, "step": obs.step, "cameras": cams,
            "proprio": {"shape": list(p.shape), "digest": digest(p)},
            "instruction": obs.instruction}


class TappedPolicy:
    """``policy`` unchanged, but every observation it is given is appended to ``path``."""

    def __init__(self, policy, path: str, context: Mapping[str, Any] | None = None,
                 sources: Mapping[str, str] | None = None):
        self._policy, self._path = policy, path
        self._context, self._sources = dict(context or {}), dict(sources or {})

    def act(self, obs):
        line = json.dumps(observation_record(obs, self._sources, self._context), sort_keys=True)
        with open(self._path, "a", encoding="utf-8") as f:  # one write per line: O_APPEND
            f.write(line + "\n")
        return self._policy.act(obs)

    def __getattr__(self, name: str) -> Any:  # spec, reset, bind, privileged, close, …
        return getattr(self._policy, name)


def tap_from_env(policy, context: Mapping[str, Any] | None = None,
                 sources: Mapping[str, str] | None = None):
    """``policy`` wrapped in a ``TappedPolicy`` when ``MAIL_TAP`` names a file, else itself."""
    path = os.environ.get(ENV)
    return TappedPolicy(policy, path, context, sources) if path else policy
