"""A MAIL Policy over Isaac-GR00T's ZMQ REQ/REP service (GR00T N1.5 / N1.6, or `mail serve`).

Protocol (``gr00t/eval/service.py``, ``gr00t/policy/server_client.py``): each request is a
map ``{"endpoint": name, "data": …, "api_token": …}`` (data and token only when present);
the reply is the endpoint's result, or ``{"error": message}``. Endpoints: ``ping``,
``get_modality_config``, ``get_action`` (N1.5: ``data`` is the flat observation, reply the
``action.*`` map; N1.6: ``data = {"observation", "options"}``, reply ``[action, info]``),
``reset`` (N1.6, ``data = {"options"}``).

Which GR00T is behind the port is read from its ``get_modality_config`` reply unless set:
a JSON-string config is N1.5 (flat observation, no ``reset``); a map tagged
``__ModalityConfig_class__`` is N1.6 with ``np.save`` arrays, one tagged
``__ModalityConfig__`` N1.6 with msgpack-numpy arrays (see :mod:`mail_groot.codec`).

Upstream's client blocks forever when a server dies (REQ ``recv`` without timeout); here
every reply is awaited ``timeout_s`` at most, after which the REQ socket — stuck in its
send/recv state machine — is closed and re-opened and the request re-sent ``retries``
times; then the query fails with a :class:`RemotePolicyError`.
"""

from __future__ import annotations

import time
import uuid
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mail_sdk import ActionChunk, CameraSpec, Observation, PolicySpec
from mail_sdk.serving import RemotePolicyError

from .codec import CodecError, ModalityConfig, make_serializer
from .layout import (AVAILABILITY, EPISODE_KEY, ROBOCASA365, ROBOCASA365_CAMERAS,
                     GrootLayout)

__all__ = ["GrootPolicy"]


class _ServerError(RemotePolicyError):
    """The server answered ``{"error": …}`` (as opposed to not answering at all)."""


class GrootPolicy:
    """GR00T N1.5 / N1.6 (or any SDK policy behind ``mail serve``) over Isaac-GR00T's ZMQ.

    Missing cameras travel as a zero image plus ``availability.<video key> = False``
    (sent to ``mail serve`` always, to other servers when ``send_availability``), for a
    MINT-patched server that masks them (eq. 11).
    """

    class Config(BaseModel):
        """Connection, wire dialect and layout. Unset fields come from the preset."""

        model_config = ConfigDict(extra="forbid")

        host: str = "127.0.0.1"
        port: int = Field(5555, ge=1, le=65535)
        api_token: str | None = None
        api: Literal["auto", "n1.5", "n1.6"] = Field(
            "auto", description="get_action/reset dialect; auto: from get_modality_config")
        wire: Literal["auto", "npy", "msgpack-numpy"] = Field(
            "auto", description="N1.6 array encoding; auto: from get_modality_config")
        observation_format: Literal["auto", "flat", "nested"] = Field(
            "auto", description="flat video.*/state.* keys (N1.5, N1.6 --use-sim-policy-"
            "wrapper) or N1.6's nested form (its default server); auto: nested for an N1.6 "
            "server that is not `mail serve`, else flat")
        preset: Literal["auto", "robocasa365", "custom"] = Field(
            "auto", description="auto: from a `mail serve` server; robocasa365; custom")
        cameras: tuple[CameraSpec, ...] | None = None
        layout: GrootLayout | None = None
        replan_steps: int | None = Field(None, gt=0, description="chunk horizon used")
        supports_masks: bool | None = None
        state_dtype: Literal["float32", "float64"] | None = Field(
            None, description="GR00T checks float32; `mail serve` keeps float64")
        send_availability: bool | None = Field(None, description="None: only to `mail serve`")
        check_modality: bool = Field(True, description="compare layout with get_modality_config")
        serializer: Literal["msgpack", "torch"] = "msgpack"
        allow_pickle: bool = Field(False, description="required by serializer 'torch' (unsafe)")
        mail_extensions: Literal["auto", "on", "off"] = "auto"
        weights: str | None = Field(
            None, description="identity of the served checkpoint (PolicySpec.weights); "
            "a `mail serve` server's own declaration is used when unset")
        timeout_s: float = Field(30.0, gt=0, description="per reply")
        connect_timeout_s: float = Field(10.0, gt=0, description="for the first ping")
        retries: int = Field(1, ge=0, le=10)

    def __init__(self, config: "GrootPolicy.Config | None" = None, **kwargs: Any) -> None:
        import zmq

        self.config = c = config if config is not None else self.Config(**kwargs)
        if c.api == "n1.5" and c.observation_format == "nested":
            raise ValueError("GR00T N1.5 servers take the flat observation only; use "
                             "observation_format: flat or api: n1.6")
        if c.api == "n1.5" and c.wire == "msgpack-numpy":
            raise ValueError("GR00T N1.5 servers read np.save arrays only; use wire: npy")
        self._serializer = make_serializer(c.serializer, allow_pickle=c.allow_pickle)
        self.api, self.revision = c.api, None
        self.address = f"tcp://{c.host}:{c.port}"
        self._zmq = zmq
        self._ctx = zmq.Context()
        self._sock = None
        self._session = uuid.uuid4().hex[:12]
        self._episode = 0
        self._seed = 0
        self._instruction = ""
        self._ping()
        self.info = self._probe() if c.mail_extensions != "off" else None
        self._ext = {"on": True, "off": False, "auto": self.info is not None}[c.mail_extensions]
        self.layout, cameras, supports_masks, dtype = self._resolve()
        self._state_dtype = np.dtype(dtype)
        self._send_flags = (self._ext if c.send_availability is None
                            else c.send_availability)
        self.modality: dict[str, ModalityConfig] | None = None
        if c.check_modality or "auto" in (c.api, c.wire):
            self._read_modality()
        if self.revision is None:  # both given, nothing read
            self.revision = "n1.5" if c.api == "n1.5" else f"n1.6-{c.wire}"
            if c.serializer == "msgpack":
                self._serializer = make_serializer("msgpack", revision=self.revision)
        self.nested = (c.observation_format == "nested" or c.observation_format == "auto"
                       and self.api == "n1.6" and self.info is None)
        if c.check_modality:
            self._check_modality()
        horizon = c.replan_steps or self.layout.horizon
        if horizon > self.layout.horizon:
            raise ValueError(f"replan_steps={horizon} exceeds the layout horizon "
                             f"{self.layout.horizon}")
        stops = [s.stop for s in self.layout.state]
        self.spec = PolicySpec(cameras=cameras, action_dim=self.layout.action_dim,
                               horizon=horizon,
                               proprio_dim=max(stops) if None not in stops else None,
                               supports_masks=supports_masks, weights=self._weights())

    def _weights(self) -> str | None:
        served = (PolicySpec.model_validate(self.info["spec"]).weights
                  if self.info is not None else None)
        mine = self.config.weights
        if mine is not None and served is not None and mine != served:
            raise ValueError(f"GR00T server {self.address} serves weights {served!r}, but the "
                             f"config says weights: {mine!r}")
        return mine or served

    # -- configuration -------------------------------------------------------------------
    def _resolve(self) -> tuple[GrootLayout, tuple[CameraSpec, ...], bool, str]:
        c, given = self.config, self.config.model_fields_set
        if c.preset == "auto":
            if self.info is None:
                raise ValueError(f"GR00T server {self.address} is not a `mail serve` server "
                                 "(no mail_info endpoint), so preset 'auto' cannot configure "
                                 "the client: set preset: robocasa365, or preset: custom with "
                                 "cameras and layout")
            spec = PolicySpec.model_validate(self.info["spec"])
            base = (GrootLayout.model_validate(self.info["layout"]), spec.cameras,
                    spec.supports_masks, "float64")
        elif c.preset == "robocasa365":
            base = (ROBOCASA365, ROBOCASA365_CAMERAS, False, "float32")
        else:
            if c.layout is None or c.cameras is None:
                raise ValueError("GR00T preset 'custom' needs cameras and layout")
            base = (c.layout, c.cameras, False, "float32")
        layout = c.layout if "layout" in given and c.layout is not None else base[0]
        cameras = tuple(c.cameras if "cameras" in given and c.cameras is not None else base[1])
        masks = c.supports_masks if c.supports_masks is not None else base[2]
        dtype = c.state_dtype or base[3]
        missing = sorted({x.name for x in cameras} - set(layout.video))
        if missing:
            raise ValueError(f"GR00T layout.video has no video key for cameras {missing}")
        return layout, cameras, bool(masks), dtype

    def _read_modality(self) -> None:
        """Fetch ``get_modality_config``; settle ``api`` and the wire revision from it."""
        reply = self._call("get_modality_config", None, requires_input=False)
        if not isinstance(reply, dict):
            raise RemotePolicyError(f"GR00T server {self.address}: get_modality_config returned "
                                    f"{type(reply).__name__}, not a map")
        self.modality, seen, c = reply, self._serializer.seen, self.config
        if self.api == "auto":
            self.api = "n1.5" if "modality-json" in seen else "n1.6"
        if self.api == "n1.5" and c.observation_format == "nested":
            raise ValueError(f"GR00T server {self.address} is N1.5 (JSON modality configs), "
                             "which takes the flat observation only; use observation_format: "
                             "flat")
        wire = c.wire if c.wire != "auto" else (
            "msgpack-numpy" if {"modality-mnp-tag", "msgpack-numpy"} & seen
            and "modality-map" not in seen else "npy")
        self.revision = "n1.5" if self.api == "n1.5" else f"n1.6-{wire}"
        lang = reply.get("language")
        if ("layout" not in c.model_fields_set and isinstance(lang, ModalityConfig)
                and len(lang.modality_keys) == 1):  # the server names its language key
            self.layout = self.layout.model_copy(update={"language": lang.modality_keys[0]})
        if c.serializer == "msgpack":
            self._serializer = make_serializer("msgpack", revision=self.revision)

    def _check_modality(self) -> None:
        reply, lay = self.modality, self.layout
        want = {"video": set(lay.video.values()), "state": {s.key for s in lay.state},
                "action": {p.key for p in lay.action}, "language": {lay.language}}
        for modality, keys in want.items():
            cfg = reply.get(modality)
            if not isinstance(cfg, ModalityConfig):
                raise ValueError(f"GR00T server {self.address}: modality config has no "
                                 f"{modality!r} entry (has {sorted(reply)})")
            if modality == "language" and not self.nested:
                continue  # flat requests name the language key in full, configs may not
            # N1.5 configs prefix the keys (video.X, state.X, action.X), N1.6 do not.
            served = {k.removeprefix(f"{modality}.") for k in cfg.modality_keys}
            absent = sorted(keys - served)
            if absent:
                raise ValueError(f"GR00T server {self.address}: {modality} keys {absent} of "
                                 f"the layout are not served (server has "
                                 f"{cfg.modality_keys}); fix the layout")
        for modality in ("video", "state"):
            t = len(reply[modality].delta_indices)
            if t != 1:
                raise ValueError(f"GR00T server {self.address} wants {t} {modality} frames "
                                 "per query (delta_indices); this adapter sends the current "
                                 "one only")
        h = len(reply["action"].delta_indices)
        if h != lay.horizon:
            raise ValueError(f"GR00T server {self.address} returns chunks of {h} actions but "
                             f"the layout says horizon {lay.horizon}")

    # -- transport -----------------------------------------------------------------------
    def _open(self) -> None:
        zmq = self._zmq
        sock = self._ctx.socket(zmq.REQ)
        sock.setsockopt(zmq.LINGER, 0)
        sock.setsockopt(zmq.SNDTIMEO, int(self.config.timeout_s * 1e3))
        sock.connect(self.address)
        self._sock = sock

    def _reset_socket(self) -> None:
        if self._sock is not None:
            self._sock.close(linger=0)
        self._sock = None

    def close(self) -> None:
        """Close the socket and the ZMQ context."""
        self._reset_socket()
        if not self._ctx.closed:
            self._ctx.term()

    def __enter__(self) -> "GrootPolicy":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 — interpreter shutdown
            pass

    def _call(self, endpoint: str, data: Any = None, *, requires_input: bool = True,
              timeout_s: float | None = None, retries: int | None = None,
              where: str = "") -> Any:
        """One request/reply with a bounded wait; raises RemotePolicyError on failure."""
        zmq = self._zmq
        request: dict[str, Any] = {"endpoint": endpoint}
        if requires_input:
            request["data"] = data
        if self.config.api_token:
            request["api_token"] = self.config.api_token
        payload = self._serializer.to_bytes(request)
        timeout_s = self.config.timeout_s if timeout_s is None else timeout_s
        attempts = 1 + (self.config.retries if retries is None else retries)
        what = f"GR00T server {self.address}: {endpoint}{' (' + where + ')' if where else ''}"
        message = None
        for _ in range(attempts):
            if self._sock is None:
                self._open()
            try:
                self._sock.send(payload)
                if self._sock.poll(int(timeout_s * 1e3), zmq.POLLIN):
                    message = self._sock.recv()
                    break
            except zmq.ZMQError:
                pass
            self._reset_socket()  # a REQ socket without its reply cannot send again
        if message is None:
            raise RemotePolicyError(f"{what}: no reply within {timeout_s:g}s "
                                    f"({attempts} attempt(s), socket reset each time); is the "
                                    "server running?")
        if message == b"ERROR":
            raise RemotePolicyError(f"{what}: server answered ERROR (wrong server or policy?)")
        try:
            reply = self._serializer.from_bytes(message)
        except CodecError as e:
            raise RemotePolicyError(f"{what}: malformed reply: {e}") from None
        if isinstance(reply, dict) and "error" in reply:
            raise _ServerError(f"{what}: server error: {reply['error']}")
        return reply

    def _ping(self) -> None:
        self._call("ping", requires_input=False, timeout_s=self.config.connect_timeout_s,
                   retries=0, where="connect")

    def _probe(self) -> dict | None:
        try:
            info = self._call("mail_info", requires_input=False, retries=0)
        except _ServerError:
            return None  # an upstream server: "Unknown endpoint: mail_info"
        return info if isinstance(info, dict) and "spec" in info else None

    # -- Policy --------------------------------------------------------------------------
    def _episode_info(self, observation: Observation | None = None) -> dict:
        info: dict[str, Any] = {"id": f"{self._session}-{self._episode}",
                                "session": self._session, "seed": self._seed}
        if observation is not None:
            info.update(step=observation.step, query=observation.query,
                        provenance={n: f.provenance.value
                                    for n, f in observation.frames.items()})
        return info

    def reset(self, seed: int, instruction: str) -> None:
        """Start an episode: N1.6 (and `mail serve`) get ``reset``; N1.5 has no such call."""
        self._episode += 1
        self._seed = int(seed)
        self._instruction = instruction
        if self.api == "n1.6" or self._ext:
            options = ({"mail": {**self._episode_info(), "instruction": instruction}}
                       if self._ext else None)
            self._call("reset", {"options": options}, where=f"seed {seed}")

    def observation(self, observation: Observation) -> dict:
        """The GR00T observation for ``observation`` (flat or nested, batch and time 1)."""
        observation.check(self.spec.cameras)
        lay, nested = self.layout, self.nested
        video, flags = {}, {}
        for cam in self.spec.cameras:
            frame = observation.frames[cam.name]
            px = frame.pixels if frame.available else np.zeros(cam.shape, np.uint8)
            key = lay.video[cam.name]
            video[key] = np.ascontiguousarray(px)[None, None]
            flags[key] = np.array([[frame.available]])
        state = {}
        proprio = observation.proprio
        for s in lay.state:
            stop = proprio.shape[0] if s.stop is None else s.stop
            if stop > proprio.shape[0]:
                raise ValueError(f"GR00T state {s.key!r} needs proprio[{s.start}:{stop}] but "
                                 f"proprio has {proprio.shape[0]} entries")
            state[s.key] = proprio[s.start:stop].astype(self._state_dtype)[None, None]
        if nested:
            obs: dict[str, Any] = {"video": video, "state": state,
                                   "language": {lay.language: [[observation.instruction]]}}
            if self._send_flags:
                obs[AVAILABILITY] = flags
        else:
            obs = {**{f"video.{k}": v for k, v in video.items()},
                   **{f"state.{k}": v for k, v in state.items()},
                   lay.language: [observation.instruction]}
            if self._send_flags:
                obs.update({f"{AVAILABILITY}.{k}": v for k, v in flags.items()})
        return obs

    def act(self, observation: Observation) -> ActionChunk:
        """Query ``get_action``; returns the first ``spec.horizon`` actions in env order."""
        obs = self.observation(observation)
        ext = self._episode_info(observation) if self._ext else None
        if self.api == "n1.6":
            data = {"observation": obs, "options": {"mail": ext} if ext else None}
        else:
            data = {**obs, EPISODE_KEY: ext} if ext else obs
        t0 = time.perf_counter()
        reply = self._call("get_action", data, where=f"query {observation.query}")
        rtt_ms = (time.perf_counter() - t0) * 1e3
        where = f"GR00T server {self.address}, reply to query {observation.query}"
        info: Any = {}
        if self.api == "n1.6":
            if not isinstance(reply, (list, tuple)) or len(reply) != 2:
                size = f" of length {len(reply)}" if isinstance(reply, (list, tuple)) else ""
                raise RemotePolicyError(f"{where}: N1.6 get_action returns [action, info], got "
                                        f"{type(reply).__name__}{size}")
            reply, info = reply
        actions = self._assemble(reply, where)
        meta: dict[str, Any] = {}
        if isinstance(info, dict) and isinstance(info.get("mail"), dict):
            meta.update(info["mail"])
        meta["remote"] = {"protocol": "groot", "address": self.address,
                          "round_trip_ms": rtt_ms}
        if isinstance(info, dict) and isinstance(info.get("server_timing"), dict):
            meta["remote"]["server_timing"] = info["server_timing"]
        return ActionChunk(actions=actions, metadata=meta)

    def _assemble(self, action: Any, where: str) -> np.ndarray:
        """Concatenate ``action.*`` parts in layout order into (horizon, action_dim)."""
        if not isinstance(action, dict):
            raise RemotePolicyError(f"{where}: expected a map of action.* arrays, got "
                                    f"{type(action).__name__}")
        lay, parts, h_seen = self.layout, [], None
        for part in lay.action:
            key = next((k for k in (f"action.{part.key}", part.key) if k in action), None)
            if key is None:
                raise RemotePolicyError(f"{where}: no 'action.{part.key}' (keys: "
                                        f"{sorted(map(str, action))})")
            a = action[key]
            if not isinstance(a, np.ndarray) or a.dtype.kind not in "fiu":
                what = f"{a.dtype} array" if isinstance(a, np.ndarray) else type(a).__name__
                raise RemotePolicyError(f"{where}: {key!r} must be a numeric array, got {what}")
            if a.ndim == 3 and a.shape[0] == 1:
                a = a[0]
            if a.ndim == 1 and part.dim == 1:
                a = a[:, None]  # some servers drop the trailing unit dimension
            if a.ndim != 2 or a.shape[1] != part.dim:
                raise RemotePolicyError(f"{where}: {key!r} has shape {a.shape}, expected "
                                        f"(1, H, {part.dim}) or (H, {part.dim})")
            if h_seen is not None and a.shape[0] != h_seen:
                raise RemotePolicyError(f"{where}: {key!r} has {a.shape[0]} steps, other parts "
                                        f"{h_seen}")
            h_seen = a.shape[0]
            if not np.all(np.isfinite(a)):
                rows = sorted(set(np.argwhere(~np.isfinite(a))[:, 0].tolist()))
                raise RemotePolicyError(f"{where}: NaN/inf in {key!r}, rows {rows}")
            parts.append(np.where(a >= 0.5, 1.0, -1.0) if part.binary else a)
        if h_seen != lay.horizon:
            raise RemotePolicyError(f"{where}: chunk of {h_seen} actions, expected "
                                    f"{lay.horizon}")
        return np.concatenate(parts, axis=1)[:self.spec.horizon]
