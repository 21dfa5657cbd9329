"""``mail serve --protocol groot``: any SDK policy behind Isaac-GR00T's ZMQ REP service.

Endpoints as in Isaac-GR00T's ``PolicyServer``: ``ping``, ``kill``, ``get_action``,
``reset``, ``get_modality_config``, plus ``mail_info`` (spec and layout, by which the MAIL
client configures itself). ``get_action`` accepts both dialects: N1.6's
``{"observation", "options"}`` (reply ``[action, info]``) and N1.5's bare observation
(reply the action map); observations flat (``video.*``) or nested (``{"video": …}``).

Answered as the upstream servers answer: arrays in the client's own wire revision
(``np.save`` or msgpack-numpy, read from its request); an unbatched request ((T, …)
arrays, N1.5's ``get_action`` convention) gets unbatched actions ((H, d)), a batched one
(B = 1) batched ones; the language as ``str``, ``[str]``, ``[[str]]`` or a 0-d string
array; modality configs as maps tagged for both N1.6 revisions, or (``api: n1.5``) as
N1.5's JSON strings with prefixed keys.

Hostile input: any failure — a malformed or multi-frame request included — is answered
``{"error": "<Type>: <message>"}`` and the server keeps serving; a message larger than
``max_message_bytes`` (by default a few times the policy's declared inputs) is refused
by ZMQ from its frame header, before it is buffered; ``kill`` is honoured only when
``allow_kill`` is set or an ``api_token`` guards the server.
"""

from __future__ import annotations

import logging
import threading
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from mail_sdk.serving import EpisodeInfo, ServedPolicy, message_limit, plain

from .codec import ModalityConfig, make_serializer
from .layout import AVAILABILITY, EPISODE_KEY, ROBOCASA365, GrootLayout, mail_layout

__all__ = ["GrootServer"]

log = logging.getLogger(__name__)


class GrootServer:
    """Isaac-GR00T's ZMQ service (as its REP servers answer REQ clients) for one
    :class:`ServedPolicy`."""

    class Config(BaseModel):
        model_config = ConfigDict(extra="forbid")

        host: str = "127.0.0.1"
        port: int = Field(5555, ge=0, le=65535, description="0: chosen by the OS")
        api_token: str | None = None
        layout: Literal["mail", "robocasa365"] | GrootLayout = Field(
            "mail", description="how the served policy's inputs/outputs are keyed")
        action_dtype: Literal["float32", "float64"] | None = Field(
            None, description="None: float64 for layout mail (bit-exact), else float32 as "
            "GR00T clients check")
        api: Literal["n1.6", "n1.5"] = Field(
            "n1.6", description="the upstream server stood in for: how get_modality_config "
            "is written (n1.5: JSON strings, prefixed keys, as N1.5 clients read them)")
        allow_kill: bool = Field(False, description="honour `kill` without an api_token")
        max_message_bytes: int | None = Field(
            None, ge=1024, description="largest request accepted; None: derived from the "
            "policy's declared inputs")
        serializer: Literal["msgpack", "torch"] = "msgpack"
        allow_pickle: bool = False

    def __init__(self, served: ServedPolicy, config: "GrootServer.Config | None" = None) -> None:
        import zmq

        self.config = c = config or self.Config()
        self.served = served
        if c.layout == "mail":
            self.layout = mail_layout(served.spec)
        elif c.layout == "robocasa365":
            self.layout = ROBOCASA365
        else:
            self.layout = c.layout
        self._check_layout()
        self._dtype = np.dtype(c.action_dtype or ("float64" if c.layout == "mail" else "float32"))
        revision = "n1.5" if c.api == "n1.5" else "n1.6-npy"
        self._serializer = make_serializer(c.serializer, allow_pickle=c.allow_pickle,
                                           revision=revision, both_tags=True)
        self._mnp = make_serializer("msgpack", revision="n1.6-msgpack-numpy", both_tags=True)
        self.max_message_bytes = c.max_message_bytes or message_limit(served.spec)
        self._zmq = zmq
        self._ctx = zmq.Context()
        # ROUTER, not REP: each reply goes to the identity its request came from, so no
        # request (multi-frame, half-sent, from a vanished or non-ZMQ peer) can leave the
        # socket unable to answer the next client. REQ clients see a REP server.
        self._sock = self._ctx.socket(zmq.ROUTER)
        self._sock.setsockopt(zmq.LINGER, 0)
        self._sock.setsockopt(zmq.MAXMSGSIZE, self.max_message_bytes)
        if c.port == 0:
            port = self._sock.bind_to_random_port(f"tcp://{c.host}")
        else:
            self._sock.bind(f"tcp://{c.host}:{c.port}")
            port = c.port
        self.address = (c.host, port)
        self._running = threading.Event()
        self._idle = threading.Event()  # no serve_forever loop is using the socket
        self._idle.set()
        self._closed = False
        self._thread: threading.Thread | None = None
        self._calls = 0  # get_action calls without episode info (upstream clients)
        self._upstream_episode = 0
        self._upstream_instruction: str | None = None
        self._endpoints = {"ping": self._ping, "kill": self._kill,
                           "get_action": self._get_action, "reset": self._reset,
                           "get_modality_config": self._modality_config,
                           "mail_info": self._mail_info}

    def _check_layout(self) -> None:
        spec, lay = self.served.spec, self.layout
        missing = sorted({c.name for c in spec.cameras} - set(lay.video))
        if missing:
            raise ValueError(f"GR00T layout has no video key for cameras {missing}")
        if lay.action_dim != spec.action_dim or lay.horizon != spec.horizon:
            raise ValueError(f"GR00T layout gives actions ({lay.horizon}, {lay.action_dim}) but "
                             f"policy {self.served.name!r} returns ({spec.horizon}, "
                             f"{spec.action_dim})")

    @property
    def url(self) -> str:
        return f"tcp://{self.address[0]}:{self.address[1]}"

    # -- lifecycle -----------------------------------------------------------------------
    def serve_forever(self) -> None:
        """Serve until :meth:`close` or an honoured ``kill``; an error escaping the loop
        (never a client's doing) propagates, so ``mail serve`` exits non-zero."""
        zmq = self._zmq
        self._running.set()
        self._idle.clear()
        try:
            self._loop(zmq)
        finally:
            self._idle.set()

    def _loop(self, zmq: Any) -> None:
        while self._running.is_set() and not self._closed:
            if not self._sock.poll(100, zmq.POLLIN):  # wake up to notice close()
                continue
            peer, *envelope = self._sock.recv_multipart()
            if b"" not in envelope:  # not a REQ envelope: nowhere to send a reply
                log.warning("GR00T request without a REQ envelope dropped")
                continue
            cut = envelope.index(b"") + 1
            frames = envelope[cut:]
            reply = self._handle(frames[0]) if len(frames) == 1 else self._error(
                ValueError(f"a GR00T request is one frame, got {len(frames)}"))
            try:
                self._sock.send_multipart([peer, *envelope[:cut], reply])
            except zmq.ZMQError as e:  # the peer is gone; the next request is unaffected
                log.warning("GR00T reply not sent: %s", e)

    def start(self) -> "GrootServer":
        self._running.set()
        self._thread = threading.Thread(target=self.serve_forever, daemon=True,
                                        name=f"groot-server:{self.address[1]}")
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop the loop (from any thread), wait for it, release the port."""
        self._closed = True
        self._running.clear()
        self._idle.wait(timeout=5)  # a ZMQ socket must not be closed under its own loop
        if self._thread is not None:
            self._thread.join(timeout=5)
        self._sock.close(linger=0)
        self._ctx.term()

    def __enter__(self) -> "GrootServer":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- protocol ------------------------------------------------------------------------
    def _error(self, e: Exception) -> bytes:
        return self._serializer.to_bytes({"error": f"{type(e).__name__}: {e}"})

    def _handle(self, message: bytes) -> bytes:
        try:
            request = self._serializer.from_bytes(message)
            out = self._mnp if "msgpack-numpy" in self._serializer.seen else self._serializer
            if not isinstance(request, dict):
                raise ValueError(f"a GR00T request is a map, got {type(request).__name__}")
            token = self.config.api_token
            if token is not None and request.get("api_token") != token:
                return self._serializer.to_bytes({"error": "Unauthorized: Invalid API token"})
            endpoint = request.get("endpoint", "get_action")
            if endpoint not in self._endpoints:
                raise ValueError(f"Unknown endpoint: {endpoint}")
            result = self._endpoints[endpoint](request.get("data") or {})
            return out.to_bytes(result)
        except Exception as e:  # noqa: BLE001 — every failure goes back to the client
            log.warning("GR00T request failed: %s: %s", type(e).__name__, e)
            return self._error(e)

    def _ping(self, data: Any) -> dict:
        return {"status": "ok", "message": "Server is running"}

    def _kill(self, data: Any) -> dict:
        if not (self.config.allow_kill or self.config.api_token):
            raise PermissionError("kill is disabled on this server: start it with an api_token "
                                  "or --option allow_kill=true")
        self._running.clear()  # the loop sends this reply, then returns
        return {"status": "ok", "message": "Server is stopping"}

    def _mail_info(self, data: Any) -> dict:
        return plain({**self.served.describe(), "layout": self.layout.model_dump(mode="json")})

    def _modality_config(self, data: Any) -> dict[str, ModalityConfig]:
        lay, n15 = self.layout, self.config.api == "n1.5"
        keys = {"video": [lay.video[c.name] for c in self.served.spec.cameras],
                "state": [s.key for s in lay.state], "action": [p.key for p in lay.action]}
        # N1.5 lists video.X / state.X / action.X; N1.6's dataclass carries three more fields.
        extra = {} if n15 else {"sin_cos_embedding_keys": None,
                                "mean_std_embedding_keys": None, "action_configs": None}
        out = {m: ModalityConfig(delta_indices=list(range(lay.horizon)) if m == "action" else [0],
                                 modality_keys=[f"{m}.{k}" if n15 else k for k in ks], **extra)
               for m, ks in keys.items()}
        out["language"] = ModalityConfig(delta_indices=[0], modality_keys=[lay.language], **extra)
        return out

    def _reset(self, data: Any) -> dict:
        options = data.get("options") if isinstance(data, dict) else None
        mail = options.get("mail") if isinstance(options, dict) else None
        if isinstance(mail, dict):
            instruction = mail.get("instruction", "")
            self.served.reset(_episode({k: v for k, v in mail.items() if k != "instruction"}),
                              str(instruction))
        else:  # an upstream client's reset: the next get_action starts a new episode (seed 0)
            self._upstream_instruction = None
        return {}

    def _get_action(self, data: Any) -> Any:
        if not isinstance(data, dict):
            raise ValueError(f"get_action data must be a map, got {type(data).__name__}")
        n16 = "observation" in data and set(data) <= {"observation", "options"}
        if n16:
            obs, options = data["observation"], data.get("options")
            ext = options.get("mail") if isinstance(options, dict) else None
        else:
            obs, ext = data, data.get(EPISODE_KEY)
        if not isinstance(obs, dict):
            raise ValueError(f"observation must be a map, got {type(obs).__name__}")
        nested = isinstance(obs.get("video"), dict)
        images, instruction, proprio, batched = self._decode(obs, nested)
        if ext is not None:
            episode = _episode(ext)
        else:  # an upstream client: an episode per reset call and instruction, seed 0
            if instruction != self._upstream_instruction:
                self._upstream_instruction = instruction
                self._upstream_episode += 1
                self._calls = 0
            episode = EpisodeInfo(id=f"groot-client-{self._upstream_episode}",
                                  session="groot-client", seed=0, step=self._calls,
                                  query=self._calls)
            self._calls += 1
        chunk, infer_ms = self.served.act(episode, instruction, images, proprio)
        action, offset = {}, 0
        for part in self.layout.action:
            arr = chunk.actions[:, offset:offset + part.dim].astype(self._dtype)
            arr = arr[None] if batched else arr
            action[part.key if nested else f"action.{part.key}"] = arr
            offset += part.dim
        if not n16:
            return action
        info = {"mail": plain(dict(chunk.metadata))} if chunk.metadata else {}
        info["server_timing"] = {"infer_ms": infer_ms}
        return [action, info]

    def _decode(self, obs: dict, nested: bool) -> tuple[dict, str, np.ndarray, bool]:
        """Images, instruction, proprio, and whether the request was batched ((B, T, …))."""
        lay = self.layout

        def get(modality: str, key: str, required: bool = True) -> Any:
            if nested:
                group = obs.get(modality)
                value = group.get(key) if isinstance(group, dict) else None
            else:
                value = obs.get(key if modality == "language" else f"{modality}.{key}")
            if value is None and required:
                where = f"{modality}[{key!r}]" if nested else (
                    key if modality == "language" else f"{modality}.{key}")
                raise ValueError(f"observation has no {where}")
            return value

        images: dict[str, np.ndarray | None] = {}
        for cam in self.served.spec.cameras:
            key = lay.video[cam.name]
            px = _current(get("video", key), f"video.{key}", 3)
            flag = get(AVAILABILITY, key, required=False)
            available = True if flag is None else bool(np.asarray(flag).reshape(-1)[-1])
            images[cam.name] = px if available else None
        parts, size, batched = [], 0, True
        for s in lay.state:
            raw = get("state", s.key)
            batched &= np.ndim(raw) >= 3  # GR00T's own test: any state (T, d) is unbatched
            v = _current(raw, f"state.{s.key}", 1)
            stop = s.start + v.shape[0] if s.stop is None else s.stop
            if v.shape[0] != stop - s.start:
                raise ValueError(f"state.{s.key} has {v.shape[0]} entries, layout says "
                                 f"{stop - s.start}")
            parts.append((s.start, v))
            size = max(size, stop)
        proprio = np.zeros(size, dtype=np.float64)
        for start, v in parts:
            proprio[start:start + v.shape[0]] = v
        return images, _instruction(get("language", lay.language), lay.language), proprio, \
            batched


def _instruction(lang: Any, key: str) -> str:
    """``str``, ``[str]`` (N1.5), ``[[str]]`` (N1.6) or a string array (0-d: GR00T's
    RoboCasa client) → the instruction."""
    if isinstance(lang, np.ndarray) and lang.dtype.kind in "US" and lang.size:
        lang = lang.reshape(-1)[0].item()
    while isinstance(lang, (list, tuple)) and lang:
        lang = lang[0]
    if isinstance(lang, bytes):
        lang = lang.decode()
    if not isinstance(lang, str):
        what = f"{lang.dtype} array" if isinstance(lang, np.ndarray) else type(lang).__name__
        raise ValueError(f"language {key!r} must hold a string, got {what}")
    return lang


def _episode(ext: Any) -> EpisodeInfo:
    try:
        return EpisodeInfo.model_validate(ext)
    except ValidationError as e:
        raise ValueError(f"malformed episode info: {e}") from None


def _current(value: Any, key: str, item_ndim: int) -> np.ndarray:
    """The last time step of batch item 0: (B, T, …) or (T, …) → (…)."""
    a = np.asarray(value) if not isinstance(value, np.ndarray) else value
    if a.ndim == item_ndim + 2:
        if a.shape[0] != 1:
            raise ValueError(f"{key}: batch size {a.shape[0]}; this server serves one rollout")
        return a[0, -1]
    if a.ndim == item_ndim + 1:
        return a[-1]
    raise ValueError(f"{key} must have shape (B, T, …) with {item_ndim} item dimension(s), "
                     f"got {a.shape}")
