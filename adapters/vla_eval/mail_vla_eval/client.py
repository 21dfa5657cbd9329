"""A MAIL Policy over vla-eval's model-server protocol (any ``vla_eval`` model server).

Protocol (``vla_eval/model_servers/serve.py``, protocol version 1): a websocket at
``ws://host:port``; the client sends ``hello`` and the server answers ``hello`` (its class
name, ``observation_params``, ``action_spec``, ``observation_spec``). ``episode_start``
(payload ``{"task": {...}}``) and ``episode_end`` get no answer unless the server fails
(``error``). Each ``observation`` (``{"images": {camera: H×W×3 uint8}, "task_description":
str, "state": array}``) gets one ``action`` (``{"actions": (D,) or (H, D)}``) with the same
``seq``, or an ``error`` (``{"error": "observation_failed: ..."}``); the connection stays open.
``GET /health`` answers 200 once the model is loaded.

Chunks and the query cadence. A server built on ``PredictModelServer`` either returns the
model's whole chunk (``chunk_size`` unset) — the client takes its first ``horizon`` actions —
or buffers it (``chunk_size: N``): it answers one action per observation and runs the model
again only when its buffer is empty. For such a server set ``server_chunk: N``: each query
sends its observation N times and collects the whole chunk, so the server's buffer is empty
after every query and the next query — the one at the fault onset T_f included, where the
engine discards the rest of the chunk (§3.2) — is a fresh model call on a fresh observation.

Missing cameras: vla-eval's servers read ``obs["images"]`` by position (pi0, OFT, GR00T,
MolmoBot, X-VLA without ``image_keys``, starVLA; OpenVLA and CogACT read only the first), so
a missing camera keeps its slot as a zero image (``missing: zero``, the default). Leaving it
out (``missing: omit``) is right only for a server that maps cameras by name and masks
absent ones: the LeRobot bridge with explicit ``image_keys`` serving pi0 / pi0.5 / SmolVLA
(then also ``supports_masks: true``). The per-server table is in this adapter's README.

Seeding: vla-eval's protocol carries no seed. ``reset(seed)`` sends it in the episode's task
map (``task.seed``), which servers ignore: for paired rollouts the served model must be
deterministic, or fix its noise server-side.
"""

from __future__ import annotations

import time
import urllib.request
from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from mail_sdk import ActionChunk, CameraSpec, FrozenModel, Observation, PolicySpec
from mail_sdk.serving import RemotePolicyError

from . import codec

__all__ = ["VlaEvalPolicy"]


class VlaEvalPolicy:
    """Any vla-eval model server as a MAIL policy."""

    class Config(FrozenModel):
        """Connection, observation layout and chunk cadence of one vla-eval model server."""

        host: str = "127.0.0.1"
        port: int = Field(8000, ge=1, le=65535)
        cameras: tuple[CameraSpec, ...] = Field(
            description="env cameras, in the order the server reads obs['images']")
        image_names: dict[str, str] = Field(
            default_factory=dict, description="camera → key in obs['images'] (default: the "
            "camera's name)")
        missing: Literal["zero", "omit"] = Field(
            "zero", description="a missing camera: a zero image in its slot, or left out of "
            "obs['images'] (only for servers that map cameras by name and mask absent ones)")
        supports_masks: bool = False
        state_key: str | None = Field("state", description="observation key of the state; "
                                      "None: no state sent")
        state_indices: tuple[int, ...] | None = None
        action_dim: int = Field(gt=0)
        action_indices: tuple[int, ...] | None = Field(
            None, description="columns of the server's action vector, in env order")
        horizon: int = Field(gt=0, description="actions used per query (spec.horizon)")
        server_chunk: int | None = Field(
            None, gt=0, description="the server's chunk_size when it buffers its chunk and "
            "answers one action per observation; unset: it answers whole chunks")
        task: dict[str, Any] = Field(default_factory=dict,
                                     description="extra entries of the episode_start task map")
        image_format: Literal["raw", "png", "jpeg"] = Field(
            "png", description="how images travel (vla-eval's default: lossless PNG)")
        timeout_s: float = Field(60.0, gt=0, description="per reply")
        connect_timeout_s: float = Field(10.0, gt=0)
        weights: str | None = Field(None, description="identity of the served checkpoint")

        @model_validator(mode="after")
        def _check(self) -> "VlaEvalPolicy.Config":
            names = {c.name for c in self.cameras}
            extra = sorted(set(self.image_names) - names)
            if extra:
                raise ValueError(f"image_names names cameras {extra} not in cameras")
            if self.action_indices is not None and len(self.action_indices) != self.action_dim:
                raise ValueError(f"action_indices has {len(self.action_indices)} entries but "
                                 f"action_dim is {self.action_dim}")
            if self.server_chunk is not None and self.horizon > self.server_chunk:
                raise ValueError(f"horizon={self.horizon} exceeds server_chunk="
                                 f"{self.server_chunk}")
            if self.supports_masks and self.missing != "omit":
                raise ValueError("supports_masks needs missing: omit (a zero image in the "
                                 "camera's slot is seen by the model)")
            return self

    def __init__(self, config: "VlaEvalPolicy.Config | None" = None, **kwargs: Any) -> None:
        self.config = c = config if config is not None else self.Config(**kwargs)
        self.uri = f"ws://{c.host}:{c.port}"
        self.spec = PolicySpec(cameras=c.cameras, action_dim=c.action_dim, horizon=c.horizon,
                               proprio_dim=None, supports_masks=c.supports_masks,
                               weights=c.weights)
        self._ws = None
        self._seq = 0
        self._episode: dict | None = None  # the episode_start payload of the open episode
        self._started = False  # sent on the current connection
        self.server: dict = {}
        self._connect()

    # -- connection ----------------------------------------------------------------------
    def _connect(self) -> None:
        from websockets.exceptions import WebSocketException
        from websockets.sync.client import connect

        c = self.config
        deadline = time.monotonic() + c.connect_timeout_s
        while True:  # bounded: a server may still be loading its model
            try:
                ws = connect(self.uri, compression=None, max_size=None, proxy=None,
                             open_timeout=max(deadline - time.monotonic(), 0.1),
                             close_timeout=1.0)
                break
            except (OSError, TimeoutError, WebSocketException) as e:
                if time.monotonic() + 0.2 >= deadline:
                    raise RemotePolicyError(
                        f"cannot reach vla-eval model server {self.uri} within "
                        f"{c.connect_timeout_s:g}s: {type(e).__name__}: {e}. Start it (e.g. "
                        f"`python -m vla_eval.model_servers.<name> --port {c.port}`) or fix "
                        "host/port") from None
                time.sleep(0.2)
        self._ws = ws
        from mail_sdk import __version__

        seq = self._send("hello", {"harness_version": f"mail-sdk {__version__}",
                                   "protocol_version": codec.PROTOCOL_VERSION,
                                   "benchmark": "mail-bench"})
        kind, payload, _ = self._recv(seq, "the hello handshake")
        if kind != "hello":
            self._drop()
            raise RemotePolicyError(f"vla-eval model server {self.uri} answered hello with "
                                    f"{kind!r}")
        if payload.get("protocol_version") != codec.PROTOCOL_VERSION:
            self._drop()
            raise RemotePolicyError(
                f"vla-eval model server {self.uri} speaks protocol version "
                f"{payload.get('protocol_version')!r}; this client speaks "
                f"{codec.PROTOCOL_VERSION}")
        self.server = payload
        self._started = False

    def _drop(self) -> None:
        ws, self._ws = self._ws, None
        if ws is not None:
            try:
                ws.close_socket()
            except Exception:  # noqa: BLE001 — already broken
                pass

    def close(self) -> None:
        """End the open episode and close the connection."""
        if self._ws is not None and self._started:
            try:
                self._send("episode_end", {})
            except RemotePolicyError:
                pass
        if self._ws is not None:
            try:
                self._ws.close()
            except Exception:  # noqa: BLE001
                pass
        self._ws = None

    def healthy(self, timeout_s: float = 2.0) -> bool:
        """``GET /health`` answered 200 within ``timeout_s``."""
        opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
        try:
            with opener.open(f"http://{self.config.host}:{self.config.port}/health",
                             timeout=timeout_s) as r:
                return r.status == 200
        except OSError:
            return False

    def _send(self, kind: str, payload: dict) -> int:
        from websockets.exceptions import ConnectionClosed

        self._seq += 1
        data = codec.pack(kind, payload, self._seq, image_format=self.config.image_format)
        try:
            self._ws.send(data)
        except (ConnectionClosed, OSError) as e:
            self._drop()
            raise RemotePolicyError(f"vla-eval model server {self.uri}: connection lost "
                                    f"sending {kind}: {e}") from None
        return self._seq

    def _recv(self, seq: int, what: str) -> tuple[str, dict, int]:
        """The answer to message ``seq``; an ``error`` for it (or for the episode start
        before it) becomes a RemotePolicyError."""
        from websockets.exceptions import ConnectionClosed

        while True:
            try:
                data = self._ws.recv(timeout=self.config.timeout_s)
            except TimeoutError:
                self._drop()  # a late answer would answer the wrong message
                raise RemotePolicyError(f"vla-eval model server {self.uri}: no answer to "
                                        f"{what} within {self.config.timeout_s:g}s") from None
            except (ConnectionClosed, OSError) as e:
                self._drop()
                raise RemotePolicyError(f"vla-eval model server {self.uri}: connection lost "
                                        f"during {what}: {e}") from None
            try:
                kind, payload, got = codec.unpack(data)
            except codec.CodecError as e:
                self._drop()
                raise RemotePolicyError(f"vla-eval model server {self.uri}: malformed answer "
                                        f"to {what}: {e}") from None
            if kind == "error":
                raise RemotePolicyError(f"vla-eval model server {self.uri} failed {what}: "
                                        f"{payload.get('error', payload)}")
            if got == seq:
                return kind, payload, got
            # an answer to an older message (a timed-out one cannot reach here): skip it

    # -- the Policy protocol -------------------------------------------------------------
    def reset(self, seed: int, instruction: str) -> None:
        """End the previous episode; the next query opens the new one with ``seed`` in its
        task map."""
        if self._ws is not None and self._started:
            self._send("episode_end", {})
        self._started = False
        self._episode = {"task": {"description": instruction, "seed": int(seed),
                                  **self.config.task}}

    def observation(self, observation: Observation) -> dict:
        """The ``observation`` payload for one query."""
        c = self.config
        images = {}
        for cam in c.cameras:
            px = observation.frames[cam.name].pixels
            if px is None and c.missing == "omit":
                continue
            images[c.image_names.get(cam.name, cam.name)] = (
                np.asarray(px) if px is not None else np.zeros(cam.shape, np.uint8))
        payload: dict[str, Any] = {"images": images,
                                   "task_description": observation.instruction}
        if c.state_key is not None:
            state = observation.proprio_at(c.state_indices)
            payload[c.state_key] = np.asarray(state, np.float64)
        return payload

    def act(self, observation: Observation) -> ActionChunk:
        c = self.config
        if self._ws is None:
            if self._episode is not None and observation.query > 0:
                raise RemotePolicyError(
                    f"vla-eval model server {self.uri}: the connection was lost mid-episode "
                    f"(query {observation.query}); a new connection is a new session on the "
                    "server, so the rollout cannot go on: re-run it (`mail run "
                    "--retry-errored`)")
            self._connect()
        if not self._started:
            if self._episode is None:
                self.reset(0, observation.instruction)
            self._send("episode_start", self._episode)
            self._started = True
        payload = self.observation(observation)
        t0 = time.perf_counter()
        rows: list[np.ndarray] = []
        for _ in range(c.server_chunk or 1):
            seq = self._send("observation", payload)
            _, reply, _ = self._recv(seq, f"the observation of query {observation.query}")
            rows.extend(self._actions(reply, observation.query))
        rtt_ms = (time.perf_counter() - t0) * 1e3
        a = np.stack(rows)
        if a.shape[0] < c.horizon:
            raise RemotePolicyError(
                f"vla-eval model server {self.uri}: {a.shape[0]} actions for query "
                f"{observation.query}, need horizon={c.horizon} (a server that buffers its "
                "chunk answers one action per observation: set server_chunk to its "
                "chunk_size)")
        return ActionChunk(actions=a[:c.horizon], metadata={"remote": {
            "protocol": "vla-eval", "uri": self.uri, "round_trip_ms": rtt_ms,
            "model_server": self.server.get("model_server")}})

    def _actions(self, reply: dict, query: int) -> list[np.ndarray]:
        c, where = self.config, f"vla-eval model server {self.uri}, query {query}"
        a = reply.get("actions")
        if not isinstance(a, np.ndarray) or a.dtype.kind not in "fiu":
            what = f"{a.dtype} array" if isinstance(a, np.ndarray) else type(a).__name__
            raise RemotePolicyError(f"{where}: 'actions' must be a numeric array, got {what} "
                                    f"(keys: {sorted(map(str, reply))})")
        if a.ndim == 1:
            a = a[None]
        if a.ndim != 2:
            raise RemotePolicyError(f"{where}: 'actions' must be (D,) or (H, D), got {a.shape}")
        if c.server_chunk is not None and a.shape[0] != 1:
            raise RemotePolicyError(f"{where}: server_chunk is set but the server answered a "
                                    f"chunk of {a.shape[0]}; unset server_chunk")
        if c.action_indices is not None:
            if max(c.action_indices) >= a.shape[1]:
                raise RemotePolicyError(f"{where}: actions have {a.shape[1]} columns but "
                                        f"action_indices reach {max(c.action_indices)}")
            a = a[:, list(c.action_indices)]
        elif a.shape[1] != c.action_dim:
            raise RemotePolicyError(f"{where}: actions have {a.shape[1]} columns, expected "
                                    f"action_dim={c.action_dim} (set action_indices)")
        if not np.all(np.isfinite(a)):
            raise RemotePolicyError(f"{where}: NaN/inf in actions")
        return list(a.astype(np.float64))
