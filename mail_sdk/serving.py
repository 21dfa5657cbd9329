"""The protocol-agnostic half of ``mail serve``: any SDK policy behind a remote protocol.

A wire protocol (openpi's websocket, Isaac-GR00T's ZMQ, …) is a plugin registered through
``register_protocols``; it decodes requests into the pieces of an :class:`Observation` and
hands them to a :class:`ServedPolicy`, which owns everything the paired benchmark needs
from a server: the episode a query belongs to (so ``reset(seed, instruction)`` happens on
the server exactly as it would in-process), replay of a query that a client re-sends
after a timeout (so a retry never advances the policy's sampling twice), and timings.

Nothing here imports a protocol library: the plugin that speaks the protocol does.
"""

from __future__ import annotations

import threading
import time
import warnings
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Protocol, runtime_checkable

import numpy as np
from pydantic import Field, ValidationError

from .errors import MailError
from .protocols import Batched, Policy, PolicySpec
from .types import ActionChunk, Frame, FrozenModel, Observation, Provenance

__all__ = [
    "RemotePolicyError", "EpisodeInfo", "ServedPolicy", "ProtocolServer", "serve",
    "is_loopback", "plain", "message_limit",
]

LOOPBACK = ("127.0.0.1", "localhost", "::1")


class RemotePolicyError(MailError, RuntimeError):
    """A remote policy failed: unreachable, timed out, server error, or a malformed reply.

    The message names the server, the query and the cause, so a rollout recorded as
    errored says why.
    """


class EpisodeInfo(FrozenModel):
    """Which client, episode and query a remote request belongs to (sent by MAIL adapters).

    Clients that do not send it (an upstream openpi or GR00T client) get one episode per
    connection (openpi) or per ``reset`` call (GR00T) and prompt, with seed 0 and a query
    counter that restarts with each episode.
    """

    id: str = Field(min_length=1, description="episode id, unique per client session")
    session: str = Field("", description="client session (one rollout worker); '' = id")
    seed: int = 0
    step: int = Field(0, ge=0)
    query: int = Field(0, ge=0)
    provenance: dict[str, Provenance] = Field(default_factory=dict)


def is_loopback(host: str) -> bool:
    return host in LOOPBACK or host.startswith("127.")


def plain(value: Any, depth: int = 0) -> Any:
    """``value`` reduced to what every wire format carries (numbers, strings, lists, dicts,
    arrays); anything else becomes its ``str``. Used for chunk metadata and server info."""
    if depth > 8:
        return str(value)
    if value is None or isinstance(value, (bool, int, float, str, bytes, np.ndarray)):
        return value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): plain(v, depth + 1) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v, depth + 1) for v in value]
    return str(value)


def message_limit(spec: PolicySpec, *, pixel_bytes: int = 1, min_side: int = 0) -> int:
    """The default largest request a server accepts for a policy declaring ``spec``.

    Twice the declared inputs — every camera at least ``min_side``² pixels (clients may
    send resized frames) of ``pixel_bytes`` per channel value (8: float64 images), proprio
    as float64 — plus 1 MiB for keys, prompt and framing. A request declaring more is
    refused from its frame header, before it is buffered.
    """
    pixels = sum(max(c.height * c.width, min_side * min_side) * 3 for c in spec.cameras)
    return 2 * (pixels * pixel_bytes + 8 * (spec.proprio_dim or 1024)) + (1 << 20)


@dataclass
class _Query:
    """One client's query waiting for (or answered by) a batch."""

    policy: Policy
    observation: Observation
    arrived: float
    chunk: ActionChunk | None = None
    infer_ms: float = 0.0
    error: BaseException | None = None


class _Batcher:
    """Gathers concurrent clients' queries into one ``act_batch`` call (mail_sdk.Batched).

    No thread of its own: a waiting client's thread runs the batch once it is full — as many
    queries as ``max_batch``, or as there are client sessions (so lockstep clients never
    wait for a client that does not exist) — or once its oldest query has waited
    ``max_wait_s``. One batch runs at a time (one model); the others queue behind it.
    """

    def __init__(self, max_batch: int, max_wait_s: float, clients: Callable[[], int]):
        self.max_batch, self.max_wait_s, self._clients = max_batch, max_wait_s, clients
        self._cv = threading.Condition()
        self._queue: list[_Query] = []
        self._busy = False
        self.batches: list[int] = []  # sizes of the batches run, for tests and benchmarks

    def act(self, policy: Policy, observation: Observation) -> tuple[ActionChunk, float]:
        q = _Query(policy, observation, time.monotonic())
        with self._cv:
            self._queue.append(q)
            self._cv.notify_all()
            while q.chunk is None and q.error is None:
                wait = None
                if not self._busy and q in self._queue:
                    full = min(self.max_batch, max(self._clients(), 1))
                    wait = self._queue[0].arrived + self.max_wait_s - time.monotonic()
                    if len(self._queue) >= full or wait <= 0:
                        batch = self._queue[:self.max_batch]
                        del self._queue[:self.max_batch]
                        self._busy = True
                        self._cv.release()
                        try:
                            self._run(batch)
                        finally:
                            self._cv.acquire()
                            self._busy = False
                            self._cv.notify_all()
                        continue
                self._cv.wait(wait)
        if q.error is not None:
            raise q.error
        return q.chunk, q.infer_ms

    def notify(self) -> None:
        """The number of clients changed: a batch waiting for one that left may run now."""
        with self._cv:
            self._cv.notify_all()

    def _run(self, batch: list[_Query]) -> None:
        t0 = time.perf_counter()
        try:
            chunks = batch[0].policy.act_batch([(q.policy, q.observation) for q in batch])
            if not isinstance(chunks, (list, tuple)) or len(chunks) != len(batch):
                raise TypeError(f"act_batch returned {type(chunks).__name__} for a batch of "
                                f"{len(batch)} queries, not a list of as many ActionChunks")
        except BaseException as e:  # noqa: BLE001 — every client of the batch gets it
            for q in batch:
                q.error = e
            return
        ms = (time.perf_counter() - t0) * 1e3
        self.batches.append(len(batch))
        for q, chunk in zip(batch, chunks):
            q.chunk, q.infer_ms = chunk, ms


@dataclass
class _Slot:
    """One policy instance and the episode it is in."""

    policy: Policy
    lock: threading.Lock = field(default_factory=threading.Lock)
    episode: tuple[str, str] | None = None  # (episode id, instruction) of the last reset
    last: tuple[tuple[str, int], ActionChunk, float] | None = None  # replay cache


class ServedPolicy:
    """An SDK policy behind a server: sessions, episodes, query replay, output checks.

    A policy is stateful (its sampling RNG advances per query), so each client session —
    one rollout worker — gets its own policy instance, at most ``sessions`` of them (extra
    instances come from ``factory``). Instances are handed out least-recently-used: when
    more clients are active than there are instances, a client whose instance was taken
    over mid-episode gets a clear error at its next query, never silently different
    actions.

    With ``max_batch`` > 1 the queries of concurrent clients are answered together, by the
    policy's ``act_batch`` (it must be :class:`mail_sdk.Batched`): each query still goes to
    its client's own instance, so every client gets exactly the chunks it would get alone.

    Args:
        policy: any object satisfying :class:`mail_sdk.Policy`.
        name: the registered name, reported in server metadata.
        factory: makes another instance of the same policy (same config) when a new client
            session arrives and every instance is in use; ``None``: only ``policy``.
        sessions: the most instances to hold (1 with no factory).
        max_batch: the most queries answered in one ``act_batch`` call (1: no batching).
        max_wait_ms: how long a query waits for others before its batch runs anyway.
    """

    def __init__(self, policy: Policy, name: str = "", *,
                 factory: Callable[[], Policy] | None = None, sessions: int = 1,
                 max_batch: int = 1, max_wait_ms: float = 5.0) -> None:
        if not isinstance(policy, Policy) or not isinstance(getattr(policy, "spec", None),
                                                            PolicySpec):
            raise TypeError(f"{type(policy).__name__} is not a Policy with a PolicySpec; "
                            "run `mail check policy NAME` to see what is missing")
        if sessions < 1:
            raise ValueError(f"sessions must be at least 1, got {sessions}")
        if max_batch < 1 or max_wait_ms < 0:
            raise ValueError(f"max_batch must be at least 1 and max_wait_ms at least 0, got "
                             f"{max_batch} and {max_wait_ms}")
        if max_batch > 1 and not isinstance(policy, Batched):
            raise ValueError(f"policy {name or type(policy).__name__!r} cannot batch queries "
                             "(it does not implement mail_sdk.Batched's act_batch); serve it "
                             "with max_batch 1")
        self.policy = policy
        self.name = name or type(policy).__name__
        self.spec: PolicySpec = policy.spec
        self.sessions = sessions if factory is not None else 1
        self._factory = factory
        self._slots = [_Slot(policy)]
        self._owner: OrderedDict[str, int] = OrderedDict()  # session → slot, LRU first
        self._lock = threading.Lock()
        self.queries = 0  # policy.act calls (replays excluded), for tests and logs
        self.batcher = _Batcher(max_batch, max_wait_ms / 1e3, lambda: len(self._owner)) \
            if max_batch > 1 else None

    @property
    def instances(self) -> int:
        """Policy instances made so far (one per concurrent client session, at most
        ``sessions``)."""
        return len(self._slots)

    def describe(self) -> dict[str, Any]:
        """What a client needs to configure itself: the policy's name and PolicySpec."""
        from . import __version__
        return {"policy": self.name, "sdk_version": __version__,
                "spec": self.spec.model_dump(mode="json"), "sessions": self.sessions,
                "max_batch": 1 if self.batcher is None else self.batcher.max_batch}

    def _slot(self, session: str) -> _Slot:
        with self._lock:
            if session in self._owner:
                self._owner.move_to_end(session)
                return self._slots[self._owner[session]]
            taken = set(self._owner.values())
            free = [i for i in range(len(self._slots)) if i not in taken]
            if free:
                i = free[0]
            elif len(self._slots) < self.sessions:
                made = self._factory()
                if made.spec != self.spec:
                    raise ValueError(f"policy {self.name!r}: a new instance declares a "
                                     "different PolicySpec than the first")
                self._slots.append(_Slot(made))
                i = len(self._slots) - 1
            else:
                _, i = self._owner.popitem(last=False)  # the least recently active client
            slot = self._slots[i]
            slot.episode, slot.last = None, None
            self._owner[session] = i
            return slot

    def reset(self, episode: EpisodeInfo, instruction: str) -> None:
        """An explicit episode start (GR00T's ``reset`` endpoint)."""
        slot = self._slot(episode.session or episode.id)
        with slot.lock:
            self._reset(slot, episode, instruction)

    @staticmethod
    def _reset(slot: _Slot, episode: EpisodeInfo, instruction: str) -> None:
        slot.policy.reset(episode.seed, instruction)
        slot.episode = (episode.id, instruction)
        slot.last = None

    def observation(self, episode: EpisodeInfo, instruction: str,
                    images: Mapping[str, np.ndarray | None], proprio: Any) -> Observation:
        """Build the Observation the policy would have received in-process.

        ``images`` maps each declared camera to its pixels, or ``None`` when unavailable.
        Raises ``ValueError`` naming the camera or field that does not fit the spec.
        """
        frames = {}
        for cam in self.spec.cameras:
            if cam.name not in images:
                raise ValueError(f"request has no entry for camera {cam.name!r} "
                                 f"(policy {self.name!r} declares "
                                 f"{[c.name for c in self.spec.cameras]})")
            px = images[cam.name]
            if px is None:
                frames[cam.name] = Frame.missing(cam.name, step=episode.step)
                continue
            px = np.asarray(px)
            cam.check_pixels(px, f"request for query {episode.query}")
            prov = episode.provenance.get(cam.name, Provenance.CAMERA)
            if prov is Provenance.MISSING:
                raise ValueError(f"camera {cam.name!r}: provenance says missing but the "
                                 "request carries pixels and availability 1")
            frames[cam.name] = Frame(camera=cam.name, pixels=px, provenance=prov,
                                     step=episode.step)
        proprio = np.asarray(proprio)
        if proprio.dtype.kind not in "fiu":
            raise ValueError(f"state must be numeric, got dtype {proprio.dtype}")
        proprio = proprio.reshape(-1)
        if self.spec.proprio_dim is not None and proprio.shape[0] != self.spec.proprio_dim:
            raise ValueError(f"state has {proprio.shape[0]} entries; policy {self.name!r} "
                             f"declares proprio_dim={self.spec.proprio_dim}")
        try:
            return Observation(frames=frames, proprio=proprio, instruction=instruction,
                               step=episode.step, query=episode.query)
        except ValidationError as e:
            raise ValueError(f"request does not make a valid Observation: {e}") from None

    def act(self, episode: EpisodeInfo, instruction: str,
            images: Mapping[str, np.ndarray | None], proprio: Any) -> tuple[ActionChunk, float]:
        """Return ``(chunk, infer_ms)`` for one query.

        The first query (q = 0) of a new episode (new id or instruction) resets the policy
        with the episode's seed; a request for the query just answered is replayed from
        cache, not re-computed. A later query of an episode this server holds no state for
        (it restarted, or handed the instance to another client) is an error.
        """
        obs = self.observation(episode, instruction, images, proprio)
        key = (episode.id, episode.query)
        slot = self._slot(episode.session or episode.id)
        with slot.lock:
            if slot.last is not None and slot.last[0] == key:
                return slot.last[1], slot.last[2]
            if slot.episode != (episode.id, instruction):
                if episode.query != 0:
                    raise ValueError(
                        f"policy {self.name!r} holds no state for episode {episode.id!r} at "
                        f"query {episode.query}: the server restarted, or more than "
                        f"sessions={self.sessions} clients were active and another took over "
                        "this one's policy instance; re-run the rollout (`mail run "
                        "--retry-errored`), and start `mail serve` with --sessions ≥ workers")
                self._reset(slot, episode, instruction)
            if self.batcher is not None:
                chunk, infer_ms = self.batcher.act(slot.policy, obs)
            else:
                t0 = time.perf_counter()
                chunk = slot.policy.act(obs)
                infer_ms = (time.perf_counter() - t0) * 1e3
            with self._lock:
                self.queries += 1
            if not isinstance(chunk, ActionChunk):
                raise TypeError(f"policy {self.name!r} returned {type(chunk).__name__}, "
                                "not an ActionChunk")
            want = (self.spec.horizon, self.spec.action_dim)
            if chunk.actions.shape != want:
                raise ValueError(f"policy {self.name!r} returned a chunk of shape "
                                 f"{chunk.actions.shape}; its spec declares {want}")
            slot.last = (key, chunk, infer_ms)
            return chunk, infer_ms


@runtime_checkable
class ProtocolServer(Protocol):
    """What a ``register_protocols`` factory returns: ``factory(served, config)``."""

    address: tuple[str, int]

    def serve_forever(self) -> None:
        """Serve in the calling thread until :meth:`close` (or the protocol's own stop
        request, e.g. GR00T's ``kill`` where enabled); raise if serving itself fails."""

    def start(self) -> "ProtocolServer":
        """Serve in a background thread; returns self."""

    def close(self) -> None:
        """Stop serving, close every connection, release the port."""


def serve(policy: Policy, protocol: str, *, host: str = "127.0.0.1", port: int = 0,
          name: str = "", factory: Callable[[], Policy] | None = None, sessions: int = 1,
          max_batch: int = 1, max_wait_ms: float = 5.0, **options: Any) -> ProtocolServer:
    """Expose ``policy`` over a registered ``protocol`` (not yet started).

    Args:
        policy: the SDK policy to expose.
        protocol: a name registered by a ``register_protocols`` hook (``mail plugins``
            lists them), e.g. ``"openpi"`` or ``"groot"``.
        host: interface to bind; loopback by default. Anything else exposes the policy
            to the network: protocols accept an API key/token for that case.
        port: TCP port; 0 lets the OS choose (read ``server.address``).
        name: policy name reported to clients.
        factory: makes further instances of the policy, one per concurrent client session
            (rollout worker), up to ``sessions``; see :class:`ServedPolicy`.
        sessions: the most policy instances to hold.
        max_batch: the most concurrent clients' queries answered in one batch (the policy
            must be :class:`mail_sdk.Batched`); 1: one query at a time.
        max_wait_ms: how long a query waits for other clients' before its batch runs.
        **options: the protocol's own config fields.

    Returns:
        The server; call ``serve_forever()`` or ``start()``, and ``close()``.
    """
    from .plugins import PluginError, get_manager, validation_summary

    entry = get_manager().get("protocols", protocol)
    server = entry.resolve()
    model = entry.config_model()
    fields = {"host": host, "port": port, **options}
    if model is None:
        raise PluginError(f"protocol {protocol!r} (plugin {entry.plugin!r}) has no Config "
                          "model; a protocol factory takes (served, config)")
    try:
        cfg = model.model_validate(fields)
    except ValidationError as e:
        raise PluginError(f"protocol {protocol!r} (plugin {entry.plugin!r}): invalid "
                          f"options: {validation_summary(e)}") from None
    if not is_loopback(host):
        warnings.warn(f"mail serve: binding {host!r} exposes the policy beyond this machine",
                      stacklevel=2)
    return server(ServedPolicy(policy, name=name, factory=factory, sessions=sessions,
                               max_batch=max_batch, max_wait_ms=max_wait_ms), cfg)
