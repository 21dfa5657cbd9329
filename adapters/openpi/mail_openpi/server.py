"""``mail serve --protocol openpi``: any SDK policy behind openpi's websocket protocol.

Same wire behaviour as openpi's ``WebsocketPolicyServer``: metadata first on connect, one
binary reply per binary request with ``"actions"`` and ``"server_timing"``, a text frame
with the traceback and close code 1011 on error, ``GET /healthz`` → 200 ``OK``. So
``openpi_client.WebsocketClientPolicy`` can drive it too (keys: ``observation/<camera>``,
``observation/state``, ``prompt``; see :func:`mail_openpi.keys.mail_keys`), or — with
``keys: libero`` (``droid``, ``aloha``, ``robocasa365``, or keys of your own) — openpi's
example clients for those robots, unchanged.

Images are taken as openpi's own servers take them: uint8 or float in [0, 1], (H, W, 3) or
(3, H, W), at the declared size or resized (``resize_with_pad`` to 224², say); each is
converted to what the served policy declares (:func:`mail_openpi.keys.to_declared_image`).
A message larger than ``max_message_bytes`` (by default a few times the declared inputs,
as float64 at 224² at least) is refused from its frame header with close code 1009.
"""

from __future__ import annotations

import http
import itertools
import logging
import threading
import time
import traceback
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from mail_sdk.serving import EpisodeInfo, ServedPolicy, message_limit, plain

from . import codec
from .keys import (EPISODE_KEY, METADATA_KEY, PRESETS, OpenPIKeys, is_parts, key_name,
                   mail_keys, read_key, to_declared_image)
from .openpi_transform import read_availability

__all__ = ["OpenPIServer"]

log = logging.getLogger(__name__)


class OpenPIServer:
    """A websocket server speaking openpi's protocol for one :class:`ServedPolicy`.

    Args:
        served: the policy, wrapped by :func:`mail_sdk.serving.serve`.
        config: bind address, optional API key, extra metadata.
    """

    class Config(BaseModel):
        model_config = ConfigDict(extra="forbid")

        host: str = "127.0.0.1"
        port: int = Field(8000, ge=0, le=65535, description="0: chosen by the OS")
        api_key: str | None = Field(None, description="require `Authorization: Api-Key …`")
        metadata: dict[str, Any] = Field(default_factory=dict, description="sent on connect")
        keys: Literal["mail", "libero", "droid", "aloha", "robocasa365"] | OpenPIKeys = Field(
            "mail", description="request keys: mail (observation/<camera>), a preset's keys "
            "(its camera names must be the served policy's), or your own")
        max_message_bytes: int | None = Field(
            None, ge=1024, description="largest request accepted; None: derived from the "
            "policy's declared inputs")

    def __init__(self, served: ServedPolicy, config: "OpenPIServer.Config | None" = None) -> None:
        from websockets.sync.server import serve

        self.config = config or self.Config()
        self.served = served
        c = self.config
        self.keys = (mail_keys(served.spec.cameras) if c.keys == "mail" else
                     PRESETS[c.keys]["keys"] if isinstance(c.keys, str) else c.keys)
        missing = sorted({cam.name for cam in served.spec.cameras} - set(self.keys.images))
        if missing:
            label = repr(c.keys) if isinstance(c.keys, str) else "(custom)"
            raise ValueError(f"openpi keys {label} have no request key for cameras {missing} "
                             f"of policy {served.name!r}; set keys to ones naming them")
        self.max_message_bytes = c.max_message_bytes or message_limit(
            served.spec, pixel_bytes=8, min_side=224)
        self.metadata = {**self.config.metadata,
                         METADATA_KEY: {**served.describe(), "keys": self.keys.model_dump(),
                                        "episode_key": EPISODE_KEY}}
        self._metadata_bytes = codec.packb(plain(self.metadata))
        self._ids = itertools.count()
        self._server = serve(self._handle, self.config.host, self.config.port,
                             compression=None, max_size=self.max_message_bytes,
                             process_request=self._process_request)
        host, port = self._server.socket.getsockname()[:2]
        self.address = (host, port)
        self._thread: threading.Thread | None = None
        self._serving = False

    @property
    def url(self) -> str:
        return f"ws://{self.address[0]}:{self.address[1]}"

    # -- lifecycle -----------------------------------------------------------------------
    def serve_forever(self) -> None:
        self._serving = True
        self._server.serve_forever()

    def start(self) -> "OpenPIServer":
        self._thread = threading.Thread(target=self.serve_forever, daemon=True,
                                        name=f"openpi-server:{self.address[1]}")
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop accepting, close every connection (code 1001), wait for their handlers.

        Call it from another thread than the one running :meth:`serve_forever`.
        """
        if self._thread is None and not self._serving:
            self._server.socket.close()  # never served: nothing else to wind down
            return
        self._server.shutdown()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def __enter__(self) -> "OpenPIServer":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- protocol ------------------------------------------------------------------------
    def _process_request(self, connection, request):
        if request.path == "/healthz":
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        key = self.config.api_key
        if key is not None and request.headers.get("Authorization") != f"Api-Key {key}":
            return connection.respond(http.HTTPStatus.UNAUTHORIZED, "invalid or missing API key\n")
        return None

    def _handle(self, conn) -> None:
        from websockets.exceptions import ConnectionClosed

        cid = next(self._ids)
        upstream = {"prompt": None, "episode": 0, "query": 0}  # for clients without episode info
        try:
            conn.send(self._metadata_bytes)
            prev_total_ms = None
            while True:
                message = conn.recv()
                t0 = time.monotonic()
                try:
                    reply = self._reply(message, cid, upstream)
                except Exception:  # noqa: BLE001 — every failure goes back to the client
                    log.exception("openpi request on connection %d failed", cid)
                    conn.send(traceback.format_exc())
                    conn.close(code=1011, reason="Internal server error. Traceback included "
                                                 "in previous frame.")
                    return
                if prev_total_ms is not None:
                    reply["server_timing"]["prev_total_ms"] = prev_total_ms
                conn.send(codec.packb(reply))
                prev_total_ms = (time.monotonic() - t0) * 1e3
        except ConnectionClosed:
            return

    def _reply(self, message: Any, cid: int, upstream: dict) -> dict:
        request = codec.unpackb(message)
        if not isinstance(request, dict):
            raise ValueError(f"an openpi request is a map, got {type(request).__name__}")
        k = self.keys
        prompt = request.get(k.prompt, "")
        if isinstance(prompt, bytes):
            prompt = prompt.decode()
        if not isinstance(prompt, str):
            raise ValueError(f"{k.prompt!r} must be a string, got {type(prompt).__name__}")
        ext = request.get(EPISODE_KEY)
        if ext is not None:
            try:
                episode = EpisodeInfo.model_validate(ext)
            except ValidationError as e:
                raise ValueError(f"malformed {EPISODE_KEY!r}: {e}") from None
        else:  # an upstream client: one episode per connection and prompt, seed 0
            if prompt != upstream["prompt"]:
                upstream.update(prompt=prompt, episode=upstream["episode"] + 1, query=0)
            q = upstream["query"]
            upstream["query"] += 1
            episode = EpisodeInfo(id=f"connection-{cid}-{upstream['episode']}",
                                  session=f"connection-{cid}", seed=0, step=q, query=q)
        flags = read_availability(request, k.availability) if k.availability else {}
        images: dict[str, np.ndarray | None] = {}
        for cam in self.served.spec.cameras:
            name = key_name(k.images[cam.name])
            where = f"image {name!r} of camera {cam.name!r}"
            images[cam.name] = (to_declared_image(_need(request, k.images[cam.name], where),
                                                  cam, where)
                                if flags.get(name, True) else None)
        if is_parts(k.state):  # several keys, each a slice of the state, in order
            state = np.concatenate([np.asarray(_need(request, part.key, "state")).reshape(-1)
                                    for part in k.state])
        else:
            state = _need(request, k.state, "state")
        chunk, infer_ms = self.served.act(episode, prompt, images, state)
        reply: dict[str, Any] = {k.actions: chunk.actions,
                                 "server_timing": {"infer_ms": infer_ms}}
        if chunk.metadata:
            reply["mail/metadata"] = plain(dict(chunk.metadata))
        return reply


def _need(request: dict, key: Any, what: str) -> Any:
    try:
        return read_key(request, key)
    except KeyError as e:
        raise ValueError(f"{what}: {e.args[0]}") from None
