"""A MAIL Policy over openpi's websocket protocol (pi0 / pi0.5 servers, or ``mail serve``).

Protocol (openpi ``serving/websocket_policy_server.py``): the client connects to
``ws://host:port`` (header ``Authorization: Api-Key …`` if a key is set); the server first
sends its metadata (a msgpack map); then each binary request (an observation dict) gets one
binary reply (a dict with ``"actions"``), or a *text* frame carrying the server's traceback,
after which the server closes with code 1011. ``GET /healthz`` answers ``OK``.

Unlike ``openpi_client.WebsocketClientPolicy``, every wait here is bounded: the connection
has an open timeout, every reply a receive timeout; a lost connection is re-opened and the
request re-sent ``retries`` times, then the query fails with a :class:`RemotePolicyError`
naming the server, the query and the cause (the bench records the rollout as errored).
"""

from __future__ import annotations

import time
import urllib.request
import uuid
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mail_sdk import ActionChunk, CameraSpec, Observation, PolicySpec
from mail_sdk.serving import RemotePolicyError

from . import codec
from .keys import (EPISODE_KEY, METADATA_KEY, PRESETS, OpenPIKeys, key_name, write_key,
                   resize_with_pad)

__all__ = ["OpenPIPolicy"]


@dataclass(frozen=True)
class _Plan:
    """The resolved configuration: preset, overrides and server metadata combined."""

    cameras: tuple[CameraSpec, ...]
    keys: OpenPIKeys
    state_indices: tuple[int, ...] | None
    state_dim: int | None
    action_indices: tuple[int, ...] | None
    action_dim: int
    action_horizon: int | None
    horizon: int
    image_size: int | None
    supports_masks: bool
    extensions: bool
    weights: str | None


class OpenPIPolicy:
    """pi0 / pi0.5 (or any SDK policy behind ``mail serve``) over openpi's websocket protocol.

    Missing cameras travel as a zero image of the request size plus availability 0 under
    ``"observation/availability"``; a server running
    :class:`mail_openpi.openpi_transform.MaskMissingCameras` turns the flags into openpi's
    ``image_mask``, so a MINT-fine-tuned policy drops those cameras' tokens (eq. 11).

    Seeding: a ``mail serve`` server resets the served policy with the benchmark seed. An
    upstream openpi server draws its noise from its own RNG and has no reset: for paired
    rollouts, restart it per rollout or fix its noise server-side.
    """

    class Config(BaseModel):
        """Connection, key mapping and action layout. Unset fields come from the preset."""

        model_config = ConfigDict(extra="forbid")

        host: str = "127.0.0.1"
        port: int = Field(8000, ge=1, le=65535)
        api_key: str | None = None
        preset: Literal["auto", "custom", "libero", "droid", "aloha", "robocasa365"] = Field(
            "auto", description="auto: take spec and keys from a `mail serve` server's "
            "metadata; libero / droid / aloha / robocasa365: openpi's servers for those "
            "robots (mail_openpi.keys.PRESETS); custom: give all fields")
        cameras: tuple[CameraSpec, ...] | None = Field(
            None, description="cameras (name, role, size of the frames the env renders)")
        keys: OpenPIKeys | None = None
        proprio_parts: tuple[str, ...] | None = Field(
            None, description="named env proprio parts (EnvSpec.proprio_parts, e.g. "
            "[joint_pos, gripper_qpos] for the droid preset) that form the proprio vector "
            "state_indices and state slices index; default: the env's own vector")
        state_indices: tuple[int, ...] | None = Field(
            None, description="proprio entries that form observation/state, in order")
        state_dim: int | None = Field(None, gt=0)
        action_dim: int | None = Field(None, gt=0, description="env action dimension")
        action_indices: tuple[int, ...] | None = Field(
            None, description="columns of the server's action vector, in env order")
        action_horizon: int | None = Field(None, gt=0, description="server chunk length")
        replan_steps: int | None = Field(
            None, gt=0, description="actions of each chunk used before re-querying "
            "(chunk horizon); keep it >= the arm's query_interval")
        image_size: int | None = Field(None, gt=0, description="resize-with-pad target")
        supports_masks: bool | None = Field(
            None, description="true for a MINT-fine-tuned server masking missing cameras")
        send_availability: bool = True
        mail_extensions: Literal["auto", "on", "off"] = Field(
            "auto", description="send episode info (seed, query) — auto: if `mail serve`")
        timeout_s: float = Field(60.0, gt=0, description="per reply; first pi0 query compiles")
        connect_timeout_s: float = Field(10.0, gt=0)
        retries: int = Field(1, ge=0, le=10, description="re-sends after a lost reply")
        weights: str | None = Field(
            None, description="identity of the served checkpoint (PolicySpec.weights); "
            "a `mail serve` server's own declaration is used when unset")

    def __init__(self, config: "OpenPIPolicy.Config | None" = None, **kwargs: Any) -> None:
        self.config = config if config is not None else self.Config(**kwargs)
        c = self.config
        self.uri = f"ws://{c.host}:{c.port}"
        self._ws = None
        self._session = uuid.uuid4().hex[:12]
        self._episode = 0
        self._seed = 0
        self.metadata: dict = {}
        self._connect(first=True)
        self._plan = self._resolve(self.metadata)
        p = self._plan
        self.spec = PolicySpec(
            cameras=p.cameras, action_dim=p.action_dim, horizon=p.horizon,
            proprio_dim=p.state_dim if p.state_indices is None else None,
            proprio_parts=c.proprio_parts, supports_masks=p.supports_masks, weights=p.weights)

    # -- configuration -------------------------------------------------------------------
    def _resolve(self, metadata: dict) -> _Plan:
        c, given = self.config, self.config.model_fields_set
        mail = metadata.get(METADATA_KEY) if isinstance(metadata, dict) else None
        if c.preset == "auto":
            if not isinstance(mail, dict):
                raise ValueError(
                    f"openpi server {self.uri} is not a `mail serve` server (its metadata has "
                    f"no {METADATA_KEY!r} entry), so preset 'auto' cannot configure the "
                    "client: set preset: robocasa365, or preset: custom with cameras, keys, "
                    "action_dim and action_horizon")
            spec = PolicySpec.model_validate(mail["spec"])
            base = {"cameras": spec.cameras, "keys": OpenPIKeys.model_validate(mail["keys"]),
                    "state_dim": spec.proprio_dim, "action_dim": spec.action_dim,
                    "action_indices": None, "action_horizon": spec.horizon,
                    "image_size": None, "supports_masks": spec.supports_masks,
                    "weights": spec.weights}
        elif c.preset in PRESETS:
            base = {**PRESETS[c.preset], "supports_masks": False}
        else:
            missing = [f for f in ("cameras", "keys", "action_dim", "action_horizon")
                       if getattr(c, f) is None]
            if missing:
                raise ValueError(f"openpi preset 'custom' needs {missing}")
            base = {"state_dim": None, "action_indices": None, "image_size": None,
                    "supports_masks": False}
        val = {f: getattr(c, f) if f in given else base.get(f) for f in (
            "cameras", "keys", "state_dim", "action_dim", "action_indices", "action_horizon",
            "image_size", "supports_masks")}
        cams = tuple(val["cameras"])
        missing = sorted({x.name for x in cams} - set(val["keys"].images))
        if missing:
            raise ValueError(f"openpi keys.images has no request key for cameras {missing}")
        if val["action_indices"] is not None and len(val["action_indices"]) != val["action_dim"]:
            raise ValueError(f"action_indices has {len(val['action_indices'])} entries but "
                             f"action_dim is {val['action_dim']}")
        horizon = c.replan_steps or base.get("replan_steps") or val["action_horizon"]
        if horizon is None:
            raise ValueError(f"openpi preset {c.preset!r}: set replan_steps or action_horizon")
        weights = base.get("weights")
        if c.weights is not None and weights is not None and c.weights != weights:
            raise ValueError(f"openpi server {self.uri} serves weights {weights!r}, but the "
                             f"config says weights: {c.weights!r}")
        if val["action_horizon"] is not None and horizon > val["action_horizon"]:
            raise ValueError(f"replan_steps={horizon} exceeds the server's action_horizon="
                             f"{val['action_horizon']}")
        ext = {"on": True, "off": False, "auto": isinstance(mail, dict)}[c.mail_extensions]
        return _Plan(cameras=cams, keys=val["keys"],
                     state_indices=c.state_indices, state_dim=val["state_dim"],
                     action_indices=val["action_indices"], action_dim=val["action_dim"],
                     action_horizon=val["action_horizon"], horizon=horizon,
                     image_size=val["image_size"], supports_masks=bool(val["supports_masks"]),
                     extensions=ext, weights=c.weights or weights)

    # -- connection ----------------------------------------------------------------------
    def _connect(self, first: bool = False) -> None:
        from websockets.exceptions import InvalidStatus, WebSocketException
        from websockets.sync.client import connect

        c = self.config
        headers = {"Authorization": f"Api-Key {c.api_key}"} if c.api_key else None
        deadline = time.monotonic() + c.connect_timeout_s
        last: Exception | None = None
        while True:  # bounded by connect_timeout_s: a server may still be starting
            left = deadline - time.monotonic()
            try:
                ws = connect(self.uri, compression=None, max_size=None, proxy=None,
                             additional_headers=headers, open_timeout=max(left, 0.1),
                             close_timeout=1.0)
                break
            except InvalidStatus as e:
                raise RemotePolicyError(f"openpi server {self.uri} refused the connection: "
                                        f"HTTP {e.response.status_code} (API key?)") from None
            except (OSError, TimeoutError, WebSocketException) as e:
                last = e
            if time.monotonic() + 0.2 >= deadline:
                raise RemotePolicyError(
                    f"cannot reach openpi server {self.uri} within {c.connect_timeout_s:g}s: "
                    f"{type(last).__name__}: {last}. Start one, e.g. `mail serve POLICY "
                    f"--protocol openpi --port {c.port}`, or fix host/port") from None
            time.sleep(0.2)
        try:
            first_frame = ws.recv(timeout=c.timeout_s)
        except Exception as e:  # noqa: BLE001
            ws.close()
            raise RemotePolicyError(f"openpi server {self.uri} sent no metadata frame after "
                                    f"connecting: {type(e).__name__}: {e}") from None
        if isinstance(first_frame, str):
            ws.close()
            raise RemotePolicyError(f"openpi server {self.uri} sent an error instead of its "
                                    f"metadata:\n{first_frame}")
        try:
            metadata = codec.unpackb(first_frame)
        except codec.CodecError as e:
            ws.close()
            raise RemotePolicyError(f"openpi server {self.uri}: malformed metadata: {e}") from None
        if not isinstance(metadata, dict):
            ws.close()
            raise RemotePolicyError(f"openpi server {self.uri}: metadata must be a map, got "
                                    f"{type(metadata).__name__}")
        if not first and _identity(metadata) != _identity(self.metadata):
            ws.close()
            raise RemotePolicyError(f"openpi server {self.uri} came back as a different "
                                    "policy (metadata changed); refusing to continue")
        self.metadata = metadata
        self._ws = ws

    def _drop(self, abort: bool = False) -> None:
        """Close the connection; ``abort``: at once, without the closing handshake (after a
        timeout, so the error comes when the timeout says, not a close timeout later)."""
        ws, self._ws = self._ws, None
        if ws is not None:
            try:
                ws.close_socket() if abort else ws.close()
            except Exception:  # noqa: BLE001 — already broken; nothing more to learn
                pass

    def close(self) -> None:
        """Close the connection (a later ``act`` reconnects)."""
        self._drop()

    def __enter__(self) -> "OpenPIPolicy":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def healthy(self, timeout_s: float = 2.0) -> bool:
        """``GET /healthz`` answered 200 within ``timeout_s``."""
        c = self.config
        opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
        try:
            with opener.open(f"http://{c.host}:{c.port}/healthz", timeout=timeout_s) as r:
                return r.status == 200
        except OSError:
            return False

    def _roundtrip(self, request: dict, query: int) -> dict:
        from websockets.exceptions import ConnectionClosed

        data = codec.packb(request)
        cause = ""
        for attempt in range(1 + self.config.retries):
            try:
                if self._ws is None:
                    self._connect()
                self._ws.send(data)
                reply = self._ws.recv(timeout=self.config.timeout_s)
            except RemotePolicyError as e:
                raise RemotePolicyError(f"query {query}: {cause + '; then ' if cause else ''}"
                                        f"{e}") from None
            except TimeoutError:
                # A late reply would answer the wrong request: drop the connection.
                self._drop(abort=True)
                cause = f"no reply within {self.config.timeout_s:g}s"
                continue
            except (ConnectionClosed, OSError) as e:
                self._drop()
                cause = f"connection lost ({type(e).__name__}: {e})"
                continue
            if isinstance(reply, str):
                self._drop()  # the server closes after an error frame
                raise RemotePolicyError(f"openpi server {self.uri} failed on query {query}:\n"
                                        f"{reply}")
            try:
                return codec.unpackb(reply)
            except codec.CodecError as e:
                raise RemotePolicyError(f"openpi server {self.uri}: malformed reply to query "
                                        f"{query}: {e}") from None
        raise RemotePolicyError(f"openpi server {self.uri}: query {query} failed after "
                                f"{1 + self.config.retries} attempt(s): {cause}")

    # -- Policy --------------------------------------------------------------------------
    def reset(self, seed: int, instruction: str) -> None:
        """Start an episode; the seed reaches a ``mail serve`` server with the next query."""
        self._episode += 1
        self._seed = int(seed)

    def request(self, observation: Observation) -> dict:
        """The openpi request for ``observation`` (what :meth:`act` sends)."""
        p = self._plan
        observation.check(p.cameras)
        req: dict[str, Any] = {}
        flags = {}
        for cam in p.cameras:
            frame = observation.frames[cam.name]
            px = frame.pixels if frame.available else np.zeros(cam.shape, np.uint8)
            if p.image_size is not None:
                px = resize_with_pad(np.asarray(px), p.image_size, p.image_size)
            px = np.asarray(px)
            write_key(req, p.keys.images[cam.name],
                np.ascontiguousarray(px.transpose(2, 0, 1)) if p.keys.channel_first else px)
            flags[key_name(p.keys.images[cam.name])] = np.bool_(frame.available)
        state = observation.proprio_at(p.state_indices)
        if p.state_dim is not None and state.shape[0] != p.state_dim:
            raise ValueError(f"openpi state must have {p.state_dim} entries, got "
                             f"{state.shape[0]}; set state_indices to pick them from proprio")
        for part in p.keys.state_parts(state.shape[0]):
            if part.stop > state.shape[0]:
                raise ValueError(f"openpi state key {key_name(part.key)!r} takes entries "
                                 f"[{part.start}:{part.stop}] of a {state.shape[0]}-entry state")
            write_key(req, part.key, np.array(state[part.start:part.stop]))
        req[p.keys.prompt] = observation.instruction
        if self.config.send_availability and p.keys.availability:
            req[p.keys.availability] = flags
        if p.extensions:
            req[EPISODE_KEY] = {
                "id": f"{self._session}-{self._episode}", "session": self._session,
                "seed": self._seed,
                "step": observation.step, "query": observation.query,
                "provenance": {n: f.provenance.value for n, f in observation.frames.items()}}
        return req

    def act(self, observation: Observation) -> ActionChunk:
        """Query the server; returns the first ``spec.horizon`` actions in env order."""
        req = self.request(observation)
        t0 = time.perf_counter()
        reply = self._roundtrip(req, observation.query)
        rtt_ms = (time.perf_counter() - t0) * 1e3
        actions = self._actions(reply, observation.query)
        meta: dict[str, Any] = {}
        if isinstance(reply.get("mail/metadata"), dict):
            meta.update(reply["mail/metadata"])
        meta["remote"] = {"protocol": "openpi", "uri": self.uri, "round_trip_ms": rtt_ms,
                          **{k: reply[k] for k in ("server_timing", "policy_timing")
                             if isinstance(reply.get(k), dict)}}
        return ActionChunk(actions=actions, metadata=meta)

    def _actions(self, reply: Any, query: int) -> np.ndarray:
        p, where = self._plan, f"openpi server {self.uri}, reply to query {query}"
        if not isinstance(reply, dict):
            raise RemotePolicyError(f"{where}: expected a map with {p.keys.actions!r}, got "
                                    f"{type(reply).__name__}")
        if p.keys.actions not in reply:
            raise RemotePolicyError(f"{where}: no {p.keys.actions!r} key (keys: "
                                    f"{sorted(map(str, reply))})")
        a = reply[p.keys.actions]
        if not isinstance(a, np.ndarray) or a.dtype.kind not in "fiu":
            what = f"{a.dtype} array" if isinstance(a, np.ndarray) else type(a).__name__
            raise RemotePolicyError(f"{where}: {p.keys.actions!r} must be a numeric array, "
                                    f"got {what}")
        if a.ndim == 3 and a.shape[0] == 1:
            a = a[0]  # a batched reply (1, H, D)
        if a.ndim != 2:
            raise RemotePolicyError(f"{where}: {p.keys.actions!r} must have shape (H, D), got "
                                    f"{a.shape}")
        h, d = a.shape
        if p.action_horizon is not None and h != p.action_horizon:
            raise RemotePolicyError(f"{where}: chunk of {h} actions, expected action_horizon="
                                    f"{p.action_horizon}")
        if h < p.horizon:
            raise RemotePolicyError(f"{where}: chunk of {h} actions, need {p.horizon}")
        if p.action_indices is not None:
            if max(p.action_indices) >= d:
                raise RemotePolicyError(f"{where}: actions have {d} columns but action_indices "
                                        f"reach {max(p.action_indices)}")
            a = a[:, list(p.action_indices)]
        elif d != p.action_dim:
            raise RemotePolicyError(f"{where}: actions have {d} columns, expected action_dim="
                                    f"{p.action_dim} (set action_indices to select them)")
        a = a[:p.horizon]
        if not np.all(np.isfinite(a)):
            rows = sorted(set(np.argwhere(~np.isfinite(a))[:, 0].tolist()))
            raise RemotePolicyError(f"{where}: NaN/inf in actions, rows {rows}")
        return a


def _identity(metadata: dict) -> Any:
    mail = metadata.get(METADATA_KEY)
    return mail if isinstance(mail, dict) else None
