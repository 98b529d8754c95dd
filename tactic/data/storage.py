"""On-disk layout of an offline dataset: memory-mapped TensorDict episodes plus JSON files.

::

    DATASET/
      metadata.json           task, robot, taxel layout (+ sha256), camera K / T_base_cam,
                              control rate, image size, row keys/shapes/dtypes, versions,
                              collection config and seed
      index.json              the episodes, in order: name, kind, rows, success, seed, ...
      stats.json              normalisation statistics, k_spr fit, summary (written at the end)
      episodes/
        expert_00000/
          episode.json        written last: rows, kind, seeds, layout, path, sizes + sha256
          td/                 ``TensorDict.memmap_`` of the (rows,) episode
        .tmp-random_00003-*   an episode being written (or left by a crash): ignored

An episode is first written into a ``.tmp-*`` directory next to its final place and then
renamed (atomic on POSIX), with ``episode.json`` as its last file: a directory without a
``.tmp-`` prefix is complete. A crash loses only the episode being written; the next
collection removes the temporary directory and redoes that episode.

Validation on load (:func:`check_episode`) names the failing episode: a missing directory,
a missing or unreadable ``episode.json``, a memmap file of the wrong size (truncated), a row
count or key that disagrees with the metadata, and, with ``deep=True``, a sha256 mismatch.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import uuid
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from tactic.data.schema import KINDS

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
META_FILE = "metadata.json"
INDEX_FILE = "index.json"
STATS_FILE = "stats.json"
EPISODE_FILE = "episode.json"
EPISODES_DIR = "episodes"
TD_DIR = "td"
TMP_PREFIX = ".tmp-"


class DatasetError(RuntimeError):
    """A dataset or one of its episodes is missing, incomplete or inconsistent."""


def episode_name(kind: str, index: int) -> str:
    """Directory name of episode ``index`` of ``kind``: ``expert_00007``."""
    if kind not in KINDS:
        raise ValueError(f"unknown episode kind {kind!r}; known kinds: {list(KINDS)}")
    return f"{kind}_{index:05d}"


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.ndarray, torch.Tensor)):
        return np.asarray(x).tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    return x


def write_json_atomic(path: Path, obj) -> None:
    """Write ``obj`` as JSON to ``path`` through a temporary file and ``os.replace``."""
    path = Path(path)
    tmp = path.with_name(f"{TMP_PREFIX}{path.name}-{uuid.uuid4().hex[:8]}")
    tmp.write_text(json.dumps(_jsonable(obj), indent=1, allow_nan=True))
    os.replace(tmp, path)


def read_json(path: Path, what: str) -> dict:
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError as e:
        raise DatasetError(f"{what}: {path} is missing") from e
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(f"{what}: {path} is not valid JSON ({e})") from e


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while b := f.read(chunk):
            h.update(b)
    return h.hexdigest()


def _files(root: Path) -> dict[str, dict]:
    """Relative path -> {"bytes", "sha256"} of every file under ``root``."""
    return {
        str(p.relative_to(root)): {"bytes": p.stat().st_size, "sha256": sha256_file(p)}
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def write_episode(root: Path, name: str, td: TensorDict, info: dict) -> Path:
    """Store one episode atomically under ``root/episodes/name``.

    Args:
        root: dataset directory.
        name: episode directory name (:func:`episode_name`).
        td: (rows,) TensorDict of the episode (see :mod:`tactic.data.schema`).
        info: JSON-able episode metadata; ``rows``, ``files`` and ``name`` are added.

    Returns:
        The episode directory.
    """
    eps = Path(root) / EPISODES_DIR
    eps.mkdir(parents=True, exist_ok=True)
    final = eps / name
    if final.exists():
        raise DatasetError(f"episode {name}: {final} already exists")
    tmp = eps / f"{TMP_PREFIX}{name}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    td.memmap(prefix=tmp / TD_DIR)  # a copy: the caller's td stays in memory
    info = {**info, "name": name, "rows": int(td.batch_size[0]), "files": _files(tmp / TD_DIR)}
    with open(tmp / EPISODE_FILE, "w") as f:
        json.dump(_jsonable(info), f, indent=1, allow_nan=True)
        f.flush()
        os.fsync(f.fileno())
    os.rename(tmp, final)
    return final


def scan_episodes(root: Path) -> dict[str, dict]:
    """Complete episodes on disk: name -> ``episode.json`` contents (unreadable ones skipped)."""
    eps = Path(root) / EPISODES_DIR
    out = {}
    if not eps.is_dir():
        return out
    for d in sorted(eps.iterdir()):
        if not d.is_dir() or d.name.startswith(TMP_PREFIX):
            continue
        try:
            out[d.name] = read_json(d / EPISODE_FILE, f"episode {d.name}")
        except DatasetError as e:
            log.warning("%s; it will be collected again", e)
    return out


def remove_incomplete(root: Path) -> list[str]:
    """Delete temporary and incomplete episode directories; returns their names.

    Only call this while no collection is writing to ``root``.
    """
    eps = Path(root) / EPISODES_DIR
    gone = []
    if not eps.is_dir():
        return gone
    for d in sorted(eps.iterdir()):
        if d.is_dir() and (d.name.startswith(TMP_PREFIX) or not (d / EPISODE_FILE).is_file()):
            shutil.rmtree(d)
            gone.append(d.name)
    return gone


def check_episode(
    root: Path, name: str, meta: dict | None = None, deep: bool = False
) -> tuple[dict, TensorDict]:
    """Validate episode ``name`` and open it (memory-mapped, read-only use).

    Args:
        root: dataset directory.
        name: episode directory name.
        meta: the dataset metadata; its ``row_keys`` (key -> shape/dtype) are checked.
        deep: also compare every file's sha256 with the one recorded at write time.

    Returns:
        (``episode.json`` contents, the (rows,) TensorDict of MemoryMappedTensors).

    Raises:
        DatasetError: naming the episode and what is wrong.
    """
    d = Path(root) / EPISODES_DIR / name
    if not d.is_dir():
        raise DatasetError(f"episode {name}: directory {d} is missing")
    info = read_json(d / EPISODE_FILE, f"episode {name}")
    for rel, f in info.get("files", {}).items():
        p = d / TD_DIR / rel
        if not p.is_file():
            raise DatasetError(f"episode {name}: file {rel} is missing")
        size = p.stat().st_size
        if size != f["bytes"]:
            raise DatasetError(
                f"episode {name}: file {rel} has {size} bytes, {f['bytes']} were written "
                "(truncated or overwritten)"
            )
        if deep and sha256_file(p) != f["sha256"]:
            raise DatasetError(f"episode {name}: file {rel} does not match its sha256")
    try:
        td = TensorDict.load_memmap(d / TD_DIR)
    except Exception as e:  # any failure to map the files means the episode is unusable
        raise DatasetError(f"episode {name}: cannot load its memmap ({e!r})") from e
    rows = info.get("rows")
    if td.batch_size != torch.Size([rows]):
        raise DatasetError(f"episode {name}: {td.batch_size[0]} rows stored, {rows} recorded")
    if meta is not None:
        for k, spec in meta["row_keys"].items():
            key = tuple(k.split("/"))
            if key not in td.keys(include_nested=True, leaves_only=True):
                raise DatasetError(f"episode {name}: key {k} is missing")
            t = td.get(key)
            if list(t.shape[1:]) != spec["shape"] or str(t.dtype) != spec["dtype"]:
                raise DatasetError(
                    f"episode {name}: {k} is {tuple(t.shape[1:])} {t.dtype}, the dataset "
                    f"declares {tuple(spec['shape'])} {spec['dtype']}"
                )
    return info, td


def key_str(key: str | tuple[str, ...]) -> str:
    """``("observation", "q")`` -> ``"observation/q"`` (JSON keys of the metadata)."""
    return key if isinstance(key, str) else "/".join(key)


def row_spec(td: TensorDict) -> dict[str, dict]:
    """key string -> {"shape", "dtype"} of every leaf of a (rows,) episode TensorDict."""
    return {
        key_str(k): {"shape": list(td.get(k).shape[1:]), "dtype": str(td.get(k).dtype)}
        for k in sorted(td.keys(include_nested=True, leaves_only=True), key=key_str)
    }


class EpisodeStore:
    """An existing dataset opened by path, validated, with memory-mapped episodes.

    Args:
        root: dataset directory.
        deep: verify every file's sha256 on open (slow for large datasets).
        kinds: only these episode kinds (default: all).

    Raises:
        DatasetError: for a missing metadata/index file, or any bad episode (named).

    Examples:
        >>> store = EpisodeStore("data/maze_small")  # doctest: +SKIP
        >>> len(store), store[0].batch_size  # doctest: +SKIP
        (40, torch.Size([151]))
    """

    def __init__(
        self, root: str | Path, deep: bool = False, kinds: tuple[str, ...] | None = None
    ) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(f"dataset {self.root} does not exist")
        self.meta = read_json(self.root / META_FILE, f"dataset {self.root}")
        if self.meta.get("format_version") != FORMAT_VERSION:
            raise DatasetError(
                f"dataset {self.root}: format version {self.meta.get('format_version')}, "
                f"this code reads {FORMAT_VERSION}"
            )
        index = read_json(self.root / INDEX_FILE, f"dataset {self.root}")
        entries = index["episodes"]
        if kinds is not None:
            entries = [e for e in entries if e["kind"] in kinds]
        self.entries: list[dict] = []
        self._tds: list[TensorDict] = []
        for e in entries:
            info, td = check_episode(self.root, e["name"], self.meta, deep=deep)
            if info["rows"] != e["rows"]:
                raise DatasetError(
                    f"episode {e['name']}: index says {e['rows']} rows, episode.json {info['rows']}"
                )
            self.entries.append(info)
            self._tds.append(td)
        stats = self.root / STATS_FILE
        self.stats = read_json(stats, f"dataset {self.root}") if stats.is_file() else None

    def __len__(self) -> int:
        return len(self._tds)

    def __getitem__(self, i: int) -> TensorDict:
        return self._tds[i]

    @property
    def names(self) -> list[str]:
        return [e["name"] for e in self.entries]

    @property
    def rows(self) -> np.ndarray:
        """(n_episodes,) rows per episode."""
        return np.array([e["rows"] for e in self.entries], dtype=np.int64)


def write_index(root: Path, episodes: dict[str, dict]) -> dict:
    """Write ``index.json`` from episode infos (name -> info), ordered by kind then index."""
    order = sorted(episodes.values(), key=lambda e: (KINDS.index(e["kind"]), e["index"]))
    keep = ("name", "kind", "index", "rows", "success", "seed", "attempt", "driver")
    index = {"format_version": FORMAT_VERSION, "episodes": [{k: e[k] for k in keep} for e in order]}
    write_json_atomic(Path(root) / INDEX_FILE, index)
    return index
