"""Rollout videos: the real streams, what the policy actually saw, and the surviving cameras.

Nothing is recorded during the benchmark. A stored rollout is re-rendered afterwards from its
frozen scene and its stored actions: the bench engine replays the episode (same query plan,
same fault schedule, same routes) with a policy that returns the stored actions, while every
camera is rendered at every step for the "real" row. The predictors run again on exactly the
frames they had at the time, so predicted views are regenerated, not stored; the replay is
checked against the store (steps, success, per-query provenance) and a mismatch is reported.

Each video frame is a grid: a header (arm, task, scene, cell, step, onset), a row with every
camera's real stream (lost cameras tagged "hidden from policy"), and a row with the policy's
input at its latest query — real pixels, predicted pixels, or a "missing" panel — with the
availability flag m and the route state (accepted / withdrawn and the failed checks) overlaid.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from ..errors import MailError

__all__ = ["Seen", "Tile", "compose_frame", "VideoWriter", "ReplayMismatch", "ReplayReport",
           "rerender", "rollout_video", "PROVENANCE_COLORS"]

# RGB borders: real camera frame, predicted frame, missing.
PROVENANCE_COLORS = {"camera": (46, 160, 67), "predicted": (47, 109, 179),
                     "missing": (192, 57, 43)}
_BG = (24, 24, 24)
_TEXT = (235, 235, 235)


@dataclass(frozen=True)
class Seen:
    """What the policy received for one camera at a query."""

    provenance: str  # "camera" | "predicted" | "missing"
    pixels: np.ndarray | None = None
    route: str | None = None
    state: str | None = None  # "accepted" | "withdrawn" | "off" | "none"
    failed: tuple[str, ...] = ()

    @property
    def available(self) -> bool:
        """The availability flag m the policy sees (eq. 5)."""
        return self.provenance != "missing"


@dataclass(frozen=True)
class Tile:
    """One camera column of the grid."""

    name: str
    role: str


def _cv2():
    import cv2

    return cv2


def _put(img: np.ndarray, text: str, org: tuple[int, int], scale: float = 0.45,
         color=_TEXT, thick: int = 1) -> None:
    cv2 = _cv2()
    # Dark outline first so the label reads on any image.
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thick + 2,
                cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, thick, cv2.LINE_AA)


def _clip_text(text: str, width: int, scale: float = 0.4, thick: int = 1) -> str:
    """``text`` shortened (with "..") to fit ``width`` pixels."""
    cv2 = _cv2()
    fits = lambda s: cv2.getTextSize(s, cv2.FONT_HERSHEY_SIMPLEX, scale, thick + 2)[0][0] <= width
    if fits(text):
        return text
    while text and not fits(text + ".."):
        text = text[:-1]
    return text + ".."


def _fit(px: np.ndarray, size: int) -> np.ndarray:
    cv2 = _cv2()
    px = np.asarray(px)
    if px.dtype != np.uint8 or px.ndim != 3 or px.shape[2] != 3:
        raise ValueError(f"video frames must be uint8 HxWx3, got {px.dtype} {px.shape}")
    interp = cv2.INTER_NEAREST if px.shape[0] < size else cv2.INTER_AREA
    return cv2.resize(px, (size, size), interpolation=interp)


def _panel(size: int, lines: Sequence[str], color) -> np.ndarray:
    img = np.full((size, size, 3), 40, np.uint8)
    cv2 = _cv2()
    # Diagonal hatching says "no pixels": a missing frame is absent, never a black image.
    for k in range(-size, size, 14):
        cv2.line(img, (k, 0), (k + size, size), (60, 60, 60), 1)
    y = size // 2 - 10 * (len(lines) - 1)
    for i, ln in enumerate(lines):
        sc = 0.5 if i == 0 else 0.4
        _put(img, _clip_text(ln, size - 12, sc), (8, y + 20 * i), sc,
             color if i == 0 else _TEXT, 2 if i == 0 else 1)
    return img


def _border(img: np.ndarray, color, w: int = 4) -> np.ndarray:
    out = img.copy()
    out[:w], out[-w:], out[:, :w], out[:, -w:] = color, color, color, color
    return out


def compose_frame(
    tiles: Sequence[Tile],
    real: Mapping[str, np.ndarray | None],
    seen: Mapping[str, Seen],
    *,
    header: Sequence[str] = (),
    lost: Iterable[str] = (),
    tile: int = 192,
    inputs: Iterable[str] | None = None,
) -> np.ndarray:
    """One grid frame: header lines, the real row, the policy-input row.

    Args:
        tiles: cameras in column order with their roles.
        real: the real rendered frame per camera (None: not rendered).
        seen: the policy's input per camera at its latest query; a camera absent here has
            not been queried yet.
        header: text lines for the top bar.
        lost: cameras whose frames are withheld from the policy now (tagged in the real row).
        tile: side of each image tile in pixels.
        inputs: the cameras the policy takes (default: all tiles); the others show a
            "not a policy input" panel in the second row.

    Returns:
        uint8 (H, W, 3), H and W multiples of 16 (what video encoders want).
    """
    if not tiles:
        raise ValueError("compose_frame: no cameras to show")
    lost = set(lost)
    inputs = {t.name for t in tiles} if inputs is None else set(inputs)
    label_h, pad, head_h = 22, 6, 10 + 20 * max(1, len(header))
    w = pad + len(tiles) * (tile + pad)
    h = head_h + 2 * (label_h + tile + pad) + pad
    W, H = -(-w // 16) * 16, -(-h // 16) * 16
    img = np.full((H, W, 3), _BG, np.uint8)
    for i, ln in enumerate(header):
        _put(img, ln, (pad + 2, 22 + 20 * i), 0.5, _TEXT, 1)
    rows_y = (head_h, head_h + label_h + tile + pad)
    for k, t in enumerate(tiles):
        x = pad + k * (tile + pad)
        # Row 1: the real stream.
        px = real.get(t.name)
        if t.name in lost:
            label, color = f"real {t.name}: hidden from policy", PROVENANCE_COLORS["missing"]
        else:
            label, color = f"real {t.name} ({t.role})", _TEXT
        y = rows_y[0]
        _put(img, _clip_text(label, tile - 4), (x + 2, y + 16), 0.4, color)
        body = _fit(px, tile) if px is not None else _panel(tile, ["not rendered"], _TEXT)
        if t.name in lost:
            body = _border(body, PROVENANCE_COLORS["missing"], 2)
        img[y + label_h:y + label_h + tile, x:x + tile] = body
        # Row 2: what the policy saw.
        s = seen.get(t.name)
        y = rows_y[1]
        if t.name not in inputs:
            label, color = "not a policy input", _TEXT
            body = _panel(tile, ["not a policy input"], _TEXT)
        elif s is None:
            label, body = "policy input: (no query yet)", _panel(tile, ["no query yet"], _TEXT)
            color = _TEXT
        else:
            color = PROVENANCE_COLORS.get(s.provenance, _TEXT)
            m = int(s.available)
            kind = "surviving camera" if s.provenance == "camera" and lost else s.provenance
            label = f"{kind} m={m}" + (f" ({s.state})" if s.route and s.state else "")
            if s.pixels is not None:
                body = _border(_fit(s.pixels, tile), color)
                if s.route:  # which route produced these pixels, on the image itself
                    _put(body, _clip_text(f"route {s.route}", tile - 12), (6, tile - 8), 0.4)
            else:
                why = []
                if s.state in ("withdrawn", "off") and s.route:
                    why.append(f"{s.route} withdrawn")
                if s.failed:
                    why.append("failed: " + ",".join(s.failed))
                if s.provenance == "predicted":
                    why.append("pixels not regenerated")
                body = _border(_panel(tile, [f"{s.provenance.upper()} m={m}"] + why, color), color)
        _put(img, _clip_text(label, tile - 4), (x + 2, y + 16), 0.4, color)
        img[y + label_h:y + label_h + tile, x:x + tile] = body
    return img


class VideoWriter:
    """Writes frames to MP4 (H.264 through imageio-ffmpeg) or, for ``.gif``, a GIF.

    An MP4 request falls back to a GIF next to it when no ffmpeg is available; ``path`` then
    names the file actually written.
    """

    def __init__(self, path: str | Path, fps: float = 20.0):
        import imageio.v2 as imageio

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fps = fps
        self.frames = 0
        self._writer = None
        if self.path.suffix.lower() != ".gif":
            try:
                import imageio_ffmpeg  # noqa: F401 — presence check

                self._writer = imageio.get_writer(self.path, fps=fps, codec="libx264",
                                                  quality=7, macro_block_size=16,
                                                  ffmpeg_log_level="error")
            except Exception:  # noqa: BLE001 — no ffmpeg here: write a GIF instead
                self.path = self.path.with_suffix(".gif")
        if self._writer is None:
            self._writer = imageio.get_writer(self.path, mode="I", duration=1000 / fps, loop=0)

    def append(self, frame: np.ndarray) -> None:
        self._writer.append_data(np.ascontiguousarray(frame))
        self.frames += 1

    def close(self) -> Path:
        self._writer.close()
        return self.path

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# -- re-rendering through the bench engine ---------------------------------------------------

class ReplayMismatch(MailError, RuntimeError):
    """The re-rendered episode differs from the stored rollout (the message says where)."""


@dataclass
class ReplayReport:
    """What a re-render did and whether it matched the store."""

    path: Path | None
    frames: int
    steps: int
    success: bool
    queries: int
    cameras: tuple[str, ...] = ()  # grid columns, left to right (every camera of the env)
    regenerated: bool = True  # predicted views were regenerated by the arm's routes
    mismatches: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def faithful(self) -> bool:
        return not self.mismatches


class _ReplayPolicy:
    """Returns the stored actions: at a query at step t, actions[t : t + h] (zero-padded)."""

    privileged = False

    def __init__(self, spec, actions: np.ndarray):
        self.spec = spec
        self.actions = np.asarray(actions, dtype=np.float64)

    def reset(self, seed: int, instruction: str) -> None:
        pass

    def act(self, observation):
        from ..types import ActionChunk

        h, d = self.spec.horizon, self.spec.action_dim
        chunk = np.zeros((h, d))
        part = self.actions[observation.step:observation.step + h]
        chunk[:len(part)] = part
        return ActionChunk(actions=chunk)


class _RecordingRouter:
    """Wraps the arm's Router; keeps what the policy saw at the latest query."""

    def __init__(self, router):
        self._router = router
        self.latest: dict[str, Seen] = {}
        self.provenance: list[dict[str, str]] = []

    def reset(self, history=()) -> None:
        self._router.reset(history)
        self.latest, self.provenance = {}, []

    def route(self, observation, executed):
        seen, records = self._router.route(observation, executed)
        role_of = {c.name: c.role for c in self._router.cameras} \
            if hasattr(self._router, "cameras") else {}
        out = {}
        for name, f in seen.frames.items():
            rr = records.get(role_of.get(name)) if role_of else None
            out[name] = Seen(provenance=f.provenance.value, pixels=f.pixels,
                             route=getattr(rr, "route", None), state=getattr(rr, "state", None),
                             failed=tuple(getattr(rr, "failed", ()) or ()))
        self.latest = out
        self.provenance.append({n: s.provenance for n, s in out.items()})
        return seen, records

    def __getattr__(self, name: str) -> Any:
        return getattr(self._router, name)


class _StoredRouter:
    """Shows the stored per-query provenance and route states without running the routes
    (used when they cannot be rebuilt here, e.g. a GPU world model): predicted frames then
    appear as labelled panels, their pixels not regenerated."""

    keeps_history = False  # no predictor runs: the engine records no proprio path for it

    def __init__(self, cameras, stored: list[dict]):
        self.cameras = tuple(cameras)
        self._stored = stored
        self.latest: dict[str, Seen] = {}
        self.provenance: list[dict[str, str]] = []

    def reset(self, history=()) -> None:  # re-rendering never forks: history is empty
        self.latest, self.provenance = {}, []

    def route(self, observation, executed):
        q = len(self.provenance)
        rec = self._stored[q] if q < len(self._stored) else {"frames": {}}
        routes = rec.get("routes") or {}
        out = {}
        for c in self.cameras:
            prov = rec["frames"].get(c.name, "missing")
            rr = routes.get(c.role.value) or {}
            px = observation.frames[c.name].pixels if prov == "camera" else None
            out[c.name] = Seen(provenance=prov, pixels=px, route=rr.get("route"),
                               state=rr.get("state"), failed=tuple(rr.get("failed") or ()))
        self.latest = out
        self.provenance.append({n: s.provenance for n, s in out.items()})
        return observation, {}


class _RecordingEnv:
    """Wraps the env: after reset and every step, renders every camera and emits a frame."""

    def __init__(self, env, cameras: Sequence[str], on_step: Callable[[int, dict], None],
                 every: int = 1):
        self._env = env
        self._cameras = list(cameras)
        self._on_step = on_step
        self._every = max(1, int(every))
        self.t = 0

    def reset(self, scene) -> None:
        self._env.reset(scene)
        self.t = 0
        self._on_step(0, self._env.render(self._cameras))

    def step(self, action) -> None:
        self._env.step(action)
        self.t += 1
        if self.t % self._every == 0:
            self._on_step(self.t, self._env.render(self._cameras))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._env, name)


def _arm_definition(store, arm: str):
    from ..arms import Arm

    for run in reversed(store.runs()):
        for d in run.get("arms") or []:
            if d.get("name") == arm:
                return Arm.model_validate(d)
    known = sorted({d.get("name") for r in store.runs() for d in r.get("arms") or []})
    raise ValueError(f"arm {arm!r} has no definition in {store.path}; arms defined: {known}")


def _find_record(store, arm: str, task: str, scene: int, cell: str, seed: int | None):
    from ..types import Cell

    if cell.upper() == "H":
        cond, onset = "H", None
    else:
        c = Cell.parse(cell)
        cond, onset = c.condition.value, c.onset
    hits = [r for r in store.rollouts([arm]) if r.task == task and r.scene == scene
            and r.condition.value == cond
            and (r.onset is None if onset is None
                 else r.onset is not None and abs(r.onset - onset) < 1e-9)
            and (seed is None or r.seed == seed)]
    if not hits:
        raise ValueError(f"no stored rollout arm={arm!r} task={task!r} scene={scene} "
                         f"cell={cell}{'' if seed is None else f' seed={seed}'} in {store.path}")
    if len(hits) > 1:
        raise ValueError(f"{len(hits)} stored rollouts match (seeds "
                         f"{sorted(r.seed for r in hits)}); pass seed=…")
    return hits[0]


def rerender(store, record, *, path: str | Path | None = None, fps: float = 20.0,
             tile: int = 192, every: int = 1, manager=None, strict: bool = False,
             on_frame: Callable[[int, np.ndarray], None] | None = None,
             regenerate: bool = True) -> ReplayReport:
    """Re-render one stored rollout into a grid video.

    Args:
        store: a ``ResultsStore`` (reads ``runs()``, ``actions(key)``, ``queries(key)``).
        record: the rollout's ``RolloutRecord``.
        path: the video file (``.mp4`` or ``.gif``); None composes frames without writing.
        fps: frames per second of the video (the suite's control rate is 20 Hz).
        tile: pixel side of each camera tile.
        every: emit a frame every ``every`` control steps.
        manager: the plugin manager (default: the process-wide one).
        strict: raise ``ReplayMismatch`` instead of listing mismatches in the report.
        on_frame: called with (control step, grid frame) for every frame composed.
        regenerate: run the arm's routes again to regenerate predicted views; False (or a
            route that cannot be built here) shows the stored provenance with labelled panels.
    """
    from ..bench.engine import RolloutJob, Worker, run_rollout
    from ..protocols import PolicySpec
    from ..types import Condition

    if record.status != "ok":
        raise ValueError(f"rollout {record.key} is {record.status} ({record.error}); only "
                         f"completed rollouts can be re-rendered")
    key = record.key
    actions = store.actions(key)
    stored_q = store.queries(key)
    if actions.size == 0 and record.steps > 0:
        raise ValueError(f"rollout {key}: the store holds no executed actions to replay")
    suite_name = store.suite_name()
    arm = _arm_definition(store, record.arm).model_copy(update={"horizon": None})
    worker = Worker(manager)
    writer: VideoWriter | None = None
    try:
        suite = worker.manager.make("suites", suite_name)
        task = next((t for t in suite.tasks if t.name == record.task), None)
        if task is None:
            raise ValueError(f"task {record.task!r} is not in suite {suite_name!r}")
        scene = next(s for s in suite.scenes(record.task) if s.index == record.scene)
        env = worker.env(suite_name, record.task)
        used = {n for q in stored_q for n in q.get("frames", {})}
        unknown = sorted(used - {c.name for c in env.spec.cameras})
        if unknown:
            raise ValueError(f"rollout {key}: cameras {unknown} are not cameras of the env")
        # The policy's cameras, in the env's order; the grid shows every camera of the env
        # (a privileged expert takes none, yet its video shows the scene and the loss).
        cams = tuple(c for c in env.spec.cameras if c.name in used)
        shown = tuple(env.spec.cameras)
        steps_q = [q["step"] for q in stored_q]
        gaps = Counter(b - a for a, b in zip(steps_q, steps_q[1:]))
        n_exec = gaps.most_common(1)[0][0] if gaps else arm.query_interval
        spec = PolicySpec(cameras=cams, action_dim=env.spec.action_dim,
                          horizon=max(1, min(n_exec, arm.query_interval)))
        notes = []
        router: _RecordingRouter | _StoredRouter
        if regenerate:
            try:
                router = _RecordingRouter(worker.router(arm, cams, env.spec))
            except Exception as e:  # noqa: BLE001 — show the stored provenance instead
                notes.append(f"routes of arm {arm.name!r} could not be rebuilt here "
                             f"({type(e).__name__}: {e}); predicted views are labelled, "
                             f"not regenerated")
                router = _StoredRouter(cams, stored_q)
        else:
            router = _StoredRouter(cams, stored_q)
        tiles = [Tile(c.name, c.role.value) for c in shown]
        cond = record.condition
        lost_roles = {r.value for r in cond.lost_roles}
        cell = "H" if cond is Condition.H else record.cell.name
        writer = VideoWriter(path, fps) if path is not None else None
        n_frames = [0]

        def on_step(t: int, imgs: dict) -> None:
            onset_passed = record.t_f is not None and t >= record.t_f
            lost = [c.name for c in shown if onset_passed and c.role.value in lost_roles]
            head = [f"{record.arm} | {record.task} scene {record.scene} | {cell} | "
                    f"seed {record.seed}",
                    f"step {t}/{record.steps}" + (f" | onset T_f = {record.t_f}"
                                                  if record.t_f is not None else "")
                    + (" | cameras lost" if onset_passed and lost else "")
                    + (f" | {'success' if record.success else 'failure'}"
                       if t == record.steps else "")]
            frame = compose_frame(tiles, imgs, router.latest, header=head, lost=lost, tile=tile,
                                  inputs=[c.name for c in cams])
            n_frames[0] += 1
            if writer is not None:
                writer.append(frame)
            if on_frame is not None:
                on_frame(t, frame)

        renv = _RecordingEnv(env, [c.name for c in shown], on_step, every)
        job = RolloutJob(arm=arm, suite=suite_name, task=task, scene=scene,
                         condition=record.condition, onset=record.onset, seed=record.seed,
                         t_healthy=record.t_healthy if cond is not Condition.H else None)
        try:
            result = run_rollout(renv, _ReplayPolicy(spec, actions), router, job)
        except Exception as e:  # noqa: BLE001 — RolloutError says where; keep that
            raise ReplayMismatch(f"re-rendering rollout {key} failed: {e}") from e
        out = writer.close() if writer is not None else None
        writer = None
    finally:
        if writer is not None:  # an error part-way: close the file, keep what was written
            writer.close()
        worker.close()
    rec = result.record
    mismatches = []
    if rec.steps != record.steps or rec.success != record.success:
        mismatches.append(f"replay ran {rec.steps} steps (success={rec.success}); the store has "
                          f"{record.steps} (success={record.success})")
    if not np.array_equal(result.actions, actions[:len(result.actions)]):
        mismatches.append("replayed actions differ from the stored ones")
    for i, (a, b) in enumerate(zip(router.provenance, stored_q)):
        if a != b.get("frames"):
            mismatches.append(f"query {i} (step {b.get('step')}): policy input {a} on replay, "
                              f"{b.get('frames')} in the store")
            break
    if len(router.provenance) != len(stored_q):
        mismatches.append(f"replay made {len(router.provenance)} queries; the store has "
                          f"{len(stored_q)}")
    if strict and mismatches:
        raise ReplayMismatch(f"rollout {key}: " + "; ".join(mismatches))
    return ReplayReport(path=out, frames=n_frames[0], steps=rec.steps, success=rec.success,
                        queries=len(router.provenance), cameras=tuple(c.name for c in shown),
                        regenerated=isinstance(router, _RecordingRouter),
                        mismatches=mismatches, notes=notes)


def rollout_video(store, *, arm: str, task: str, scene: int, cell: str, seed: int | None = None,
                  path: str | Path | None = None, **kwargs: Any) -> ReplayReport:
    """Find the stored rollout (arm, task, scene, cell ∈ {H, W30 … B60}) and re-render it.

    ``path`` defaults to ``<store stem>-<arm>-<task>-<scene>-<cell>.mp4`` beside the store.
    """
    record = _find_record(store, arm, task, scene, cell, seed)
    if path is None:
        safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in arm)
        path = Path(store.path).with_name(
            f"{Path(store.path).stem}-{safe}-{task}-{scene}-{cell.upper()}.mp4")
    return rerender(store, record, path=path, **kwargs)
