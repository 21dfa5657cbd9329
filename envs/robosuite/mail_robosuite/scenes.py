"""The frozen-scene store: every scene's settled state, written once, content-hashed, verified.

Paper §3.2: "for each scene, we save the episode metadata and a settled simulator state
immediately before policy execution"; every rollout of every arm starts from it. A scene is:

* its **episode metadata** (JSON: identity, seed, object placements, simulator ep_meta),
* its **model XML** (gzip, content-addressed: ``models/<sha256[:16]>.xml.gz``, so the tasks of
  the embedded suite share one model per task and RoboCasa's per-scene kitchens dedupe), and
* its **settled state**: an exact snapshot (``snapshot.py``) taken after the settling steps.

Layout under the store root::

    manifest.json             format, suite, suite-data hash, versions, every file's sha256
    models/<hash>.xml.gz      model XMLs
    <task>/<split>.json       per scene: index, seed, model, state offset/length/sha256, episode
    <task>/<split>.bin.gz     the scenes' snapshots back to back (gzip)

Everything is checked on use: a file whose hash differs from the manifest, or a scene whose
state differs from its recorded hash, is refused with an error naming the file. The store
also refuses to serve scenes built from different suite data (an edited YAML needs a rebuild).
A scene is a pure function of (suite data, task, split, index): building never depends on how
many scenes were built before it in the same process (robocasa issue #218).
"""

from __future__ import annotations

import gzip
import hashlib
import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Iterable

from mail_sdk.errors import MailError
from mail_sdk.protocols import Scene

from .suites import SPLITS, SuiteData, scene_seed

__all__ = ["SceneError", "SceneStore", "FrozenScene", "build_scenes", "FORMAT"]

FORMAT = 1
MANIFEST = "manifest.json"


class SceneError(MailError, RuntimeError):
    """A scene store is missing, stale or corrupt; the message names the file and the fix."""


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _gzip(data: bytes) -> bytes:
    # mtime=0 and no file name: the same XML always gives the same bytes.
    return gzip.compress(data, compresslevel=9, mtime=0)


@dataclass(frozen=True)
class FrozenScene:
    """What a backend returns for one scene at build time."""

    state: bytes
    model_xml: str
    episode: dict[str, Any]


class SceneStore:
    """Read access to one suite's frozen scenes (see the module docstring for the layout).

    Args:
        root: the store directory.
        data: the suite data the scenes must have been built from.
    """

    def __init__(self, root: str | os.PathLike, data: SuiteData):
        self.root = Path(root)
        self.data = data
        self._manifest: dict | None = None
        self._splits: dict[tuple[str, str], tuple[dict[int, dict], bytes]] = {}
        self._models: dict[str, str] = {}

    # -- locations -----------------------------------------------------------------------
    @staticmethod
    def packaged_root(suite: str) -> Path:
        return Path(str(resources.files("mail_robosuite") / "scenes" / suite))

    @staticmethod
    def cache_root(suite: str) -> Path:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        return Path(base) / "mail-sdk" / "scenes" / suite

    @classmethod
    def default_root(cls, data: SuiteData) -> Path:
        """$MAIL_SCENES_DIR/<suite>, else the package (shipped suites), else ~/.cache."""
        env = os.environ.get("MAIL_SCENES_DIR")
        if env:
            return Path(env) / data.name
        return cls.packaged_root(data.name) if data.shipped else cls.cache_root(data.name)

    @classmethod
    def open(cls, data: SuiteData, scenes_dir: str | os.PathLike | None = None) -> "SceneStore":
        """The store of ``data``: ``scenes_dir/<suite>`` if given, else the default root."""
        root = Path(scenes_dir) / data.name if scenes_dir is not None else cls.default_root(data)
        return cls(root, data)

    # -- manifest and files --------------------------------------------------------------
    def exists(self) -> bool:
        return (self.root / MANIFEST).is_file()

    @property
    def manifest(self) -> dict:
        if self._manifest is None:
            path = self.root / MANIFEST
            if not path.is_file():
                raise SceneError(
                    f"no frozen scenes for suite {self.data.name!r} at {self.root} "
                    f"({MANIFEST} missing): run `mail scenes build {self.data.name} "
                    f"--out {self.root.parent}`")
            try:
                m = json.loads(path.read_text())
            except (OSError, ValueError) as e:
                raise SceneError(f"{path}: unreadable scene manifest ({e})") from e
            if m.get("format") != FORMAT or m.get("suite") != self.data.name:
                raise SceneError(f"{path}: manifest of format {m.get('format')} for suite "
                                 f"{m.get('suite')!r}; expected format {FORMAT} for "
                                 f"{self.data.name!r}")
            if m.get("suite_sha256") != self.data.sha256():
                raise SceneError(
                    f"{path}: scenes were built from different suite data than "
                    f"the suite file of {self.data.name!r} now holds (hash "
                    f"{str(m.get('suite_sha256'))[:12]} vs {self.data.sha256()[:12]}); rebuild "
                    f"with `mail scenes build {self.data.name} --force`")
            self._manifest = m
        return self._manifest

    def _read(self, rel: str) -> bytes:
        """Read a store file and check it against the manifest's hash."""
        want = self.manifest["files"].get(rel)
        path = self.root / rel
        if want is None:
            raise SceneError(f"{path}: not listed in {self.root / MANIFEST}")
        try:
            data = path.read_bytes()
        except OSError as e:
            raise SceneError(f"{path}: cannot read scene file ({e}); rebuild with "
                             f"`mail scenes build {self.data.name} --force`") from e
        got = sha256(data)
        if got != want:
            raise SceneError(f"{path}: content hash {got[:16]} differs from the manifest's "
                             f"{want[:16]}; refusing to run this scene file (rebuild with "
                             f"`mail scenes build {self.data.name} --force`)")
        return data

    def _split(self, task: str, split: str) -> tuple[dict[int, dict], bytes]:
        key = (task, split)
        if key not in self._splits:
            tasks = self.manifest["tasks"]
            if task not in tasks:
                raise SceneError(f"{self.root / MANIFEST}: no scenes for task {task!r} (built: "
                                 f"{', '.join(sorted(tasks)) or 'none'}); run `mail scenes "
                                 f"build {self.data.name} --task {task}`")
            meta = json.loads(self._read(f"{task}/{split}.json"))
            blob = gzip.decompress(self._read(f"{task}/{split}.bin.gz"))
            self._splits[key] = ({e["index"]: e for e in meta["scenes"]}, blob)
        return self._splits[key]

    def entry(self, scene: Scene) -> dict:
        if scene.suite != self.data.name:
            raise SceneError(f"scene {scene.key} belongs to suite {scene.suite!r}, this store "
                             f"holds {self.data.name!r}")
        entries, _ = self._split(scene.task, scene.split)
        if scene.index not in entries:
            raise SceneError(f"{self.root / scene.task / (scene.split + '.json')}: no scene "
                             f"{scene.index} (has {len(entries)})")
        e = entries[scene.index]
        if e["seed"] != scene.seed:
            raise SceneError(f"{self.root / scene.task / (scene.split + '.json')}: scene "
                             f"{scene.index} was frozen with seed {e['seed']}, asked for "
                             f"{scene.seed}")
        return e

    def state(self, scene: Scene) -> bytes:
        """The scene's settled-state snapshot, hash-checked."""
        e = self.entry(scene)
        _, blob = self._split(scene.task, scene.split)
        state = blob[e["offset"]:e["offset"] + e["length"]]
        if sha256(state) != e["sha256"]:
            raise SceneError(f"{self.root / scene.task / (scene.split + '.bin.gz')}: scene "
                             f"{scene.index} fails its hash; refusing to run it")
        return state

    def episode(self, scene: Scene) -> dict[str, Any]:
        """The scene's episode metadata (identity, seed, placements, simulator ep_meta)."""
        return dict(self.entry(scene)["episode"])

    def model_sha256(self, scene: Scene) -> str:
        return self.entry(scene)["model_sha256"]

    def model_xml(self, scene: Scene) -> str:
        """The scene's model XML (normalised paths), hash-checked."""
        e = self.entry(scene)
        if e["model"] not in self._models:
            xml = gzip.decompress(self._read(e["model"])).decode()
            if sha256(xml.encode()) != e["model_sha256"]:
                raise SceneError(f"{self.root / e['model']}: model XML fails its hash")
            self._models[e["model"]] = xml
        return self._models[e["model"]]

    def task_model_sha256(self, task: str) -> set[str]:
        """The model hashes the task's scenes use (one for a robosuite task)."""
        return {e["model_sha256"] for split in SPLITS if self.manifest["tasks"].get(task, {})
                .get("splits", {}).get(split) for e in self._split(task, split)[0].values()}

    def verify(self) -> list[str]:
        """Check every file and every scene; returns the problems found (empty = all good)."""
        problems: list[str] = []
        try:
            m = self.manifest
        except SceneError as e:
            return [str(e)]
        for rel in sorted(m["files"]):
            try:
                self._read(rel)
            except SceneError as e:
                problems.append(str(e))
        for task in self.data.task_names:
            if task not in m["tasks"]:
                problems.append(f"{self.root / MANIFEST}: task {task!r} has no scenes")
                continue
            for split in SPLITS:
                want = self.data.n_scenes(split)
                try:
                    entries, _ = self._split(task, split)
                except SceneError as e:
                    problems.append(str(e))
                    continue
                if sorted(entries) != list(range(want)):
                    problems.append(f"{self.root / task / (split + '.json')}: has scenes "
                                    f"{len(entries)}, suite data asks for {want}")
                for i, e in sorted(entries.items()):
                    sc = Scene(suite=self.data.name, task=task, index=i, split=split,
                               seed=scene_seed(self.data.name, task, split, i))
                    try:
                        self.state(sc)
                        self.model_xml(sc)
                    except SceneError as err:
                        problems.append(str(err))
        return problems


def _write(path: Path, data: bytes) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return sha256(data)


def build_scenes(
    data: SuiteData,
    freeze: Callable[[str], Callable[[str, int, int], FrozenScene]],
    root: str | os.PathLike | None = None,
    *,
    tasks: Iterable[str] | None = None,
    force: bool = False,
    missing: bool = False,
    log: Callable[[str], None] = print,
    versions: dict[str, str] | None = None,
) -> Path:
    """Freeze every scene of ``data`` (or of ``tasks``) into a store at ``root``.

    Args:
        data: the suite.
        freeze: ``freeze(task)`` → a function ``(split, index, seed) → FrozenScene``; the
            backend builds one environment per task and freezes its scenes in turn.
        root: the directory that holds suites' stores; the store is ``root/<suite>``
            (default: ``SceneStore.default_root``).
        tasks: only these tasks (the others keep their scenes when the store exists).
        force: replace existing scenes; without it an existing task is an error.
        missing: build only the tasks the (current) store lacks: a setup script run again.
        log: progress lines.
        versions: simulator versions to record in the manifest.

    Returns:
        The store directory.
    """
    root = Path(root) / data.name if root is not None else SceneStore.default_root(data)
    names = list(tasks) if tasks is not None else list(data.task_names)
    for t in names:
        data.task(t)
    old: dict | None = None
    if (root / MANIFEST).is_file():
        old = json.loads((root / MANIFEST).read_text())
        stale = old.get("suite_sha256") != data.sha256() or old.get("format") != FORMAT
        have = set(old.get("tasks", {}))
        if missing and not stale and not force:
            names = [t for t in names if t not in have]
            if not names:
                log(f"{root}: every task asked for is already built")
                return root
        if not force and (stale or have & set(names)):
            what = "stale (built from other suite data)" if stale else \
                f"already has tasks {sorted(have & set(names))}"
            raise SceneError(f"{root}: scene store {what}; scenes are written once — pass "
                             "--force to rebuild")
        if stale:
            old = None
    # Build in a sibling temp dir, then swap in: a crash never leaves a half-written store.
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{root.name}-build-", dir=root.parent))
    try:
        files: dict[str, str] = {}
        task_index: dict[str, Any] = {}
        if old is not None:
            keep = {t: v for t, v in old["tasks"].items() if t not in names}
            for t, v in keep.items():
                task_index[t] = v
                for rel in v["files"]:
                    shutil.copy2(root / rel, _mk(tmp / rel))
                    files[rel] = old["files"][rel]
        for task in names:
            t0 = time.perf_counter()
            freeze_one = freeze(task)
            used: list[str] = []
            splits = {}
            for split in SPLITS:
                entries, blob, off = [], bytearray(), 0
                for i in range(data.n_scenes(split)):
                    seed = scene_seed(data.name, task, split, i)
                    fs = freeze_one(split, i, seed)
                    xml = fs.model_xml.encode()
                    msha = sha256(xml)
                    mrel = f"models/{msha[:16]}.xml.gz"
                    if mrel not in files:
                        files[mrel] = _write(tmp / mrel, _gzip(xml))
                    if mrel not in used:
                        used.append(mrel)
                    entries.append({"index": i, "seed": seed, "model": mrel, "model_sha256": msha,
                                    "offset": off, "length": len(fs.state),
                                    "sha256": sha256(fs.state), "episode": fs.episode})
                    blob += fs.state
                    off += len(fs.state)
                jrel, brel = f"{task}/{split}.json", f"{task}/{split}.bin.gz"
                files[jrel] = _write(tmp / jrel, json.dumps(
                    {"task": task, "split": split, "scenes": entries}, indent=1,
                    sort_keys=True).encode())
                files[brel] = _write(tmp / brel, _gzip(bytes(blob)))
                splits[split] = jrel
            task_index[task] = {"splits": splits, "files": sorted(used + [
                f"{task}/{s}.{ext}" for s in SPLITS for ext in ("json", "bin.gz")])}
            log(f"{task}: froze {data.n_bench} bench + {data.n_train} train scenes in "
                f"{time.perf_counter() - t0:.1f} s")
        # Shared model files kept from old tasks are listed there; drop unreferenced ones.
        referenced = {r for v in task_index.values() for r in v["files"]}
        files = {r: h for r, h in files.items() if r in referenced}
        manifest = {"format": FORMAT, "suite": data.name, "suite_sha256": data.sha256(),
                    "built_with": dict(sorted((versions or {}).items())),
                    "tasks": dict(sorted(task_index.items())), "files": dict(sorted(files.items()))}
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
        if root.exists():
            shutil.rmtree(root)
        tmp.rename(root)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if hasattr(freeze, "close"):
            freeze.close()
    return root


def _mk(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return path
