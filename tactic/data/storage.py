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
        .tmp-random_00003-PID-HEX   an episode being written (or left by a crash): ignored
      quarantine/             broken episodes moved aside by a collection (never read)
      .collect.lock           held (``fcntl.flock``) by the collection writing the dataset
      .collect.writers        held shared by that collection's worker processes

An episode is first written into a ``.tmp-*`` directory next to its final place and then
renamed (atomic on POSIX), with ``episode.json`` as its last file: a directory without a
``.tmp-`` prefix is complete. A crash loses only the episode being written; the next
collection removes the temporary directory and redoes that episode.

Only directories named like an episode of the dataset (``expert_00007``) whose
``episode.json`` names that same episode are the dataset's episodes (:func:`scan_dataset`).
Anything else under ``episodes/`` (a user's backup copy, a notes folder) is left alone and
never indexed; the only directories a collection deletes are the writer's own temporary
ones (:func:`remove_temporary`); a broken episode is moved to ``quarantine/``
(:func:`quarantine`) and collected again.

Validation on load (:func:`check_episode`) names the failing episode: a missing directory,
a missing or unreadable ``episode.json``, a field that is not a plain tensor (pickled
non-tensor data is refused before anything is loaded, :func:`check_memmap_tree`), a memmap
file of the wrong size (truncated), a row count or key that disagrees with the metadata,
and, with ``deep=True``, a sha256 mismatch or a value that is not finite
(:func:`check_values`).
"""

from __future__ import annotations

import dataclasses
import errno
import fcntl
import hashlib
import json
import logging
import os
import re
import shutil
import time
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
QUARANTINE_DIR = "quarantine"
LOCK_FILE = ".collect.lock"
WRITERS_FILE = ".collect.writers"
# no stored quantity (m, rad, rad/s, N, image values) comes near this; a larger magnitude is
# corruption (e.g. a memmap overwritten with 1e30), like NaN and inf
MAX_ABS_VALUE = 1e6

_KIND_RE = "|".join(re.escape(k) for k in KINDS)
EPISODE_RE = re.compile(rf"^({_KIND_RE})_(\d{{5}})$")
# the writer's own temporary episode directories: .tmp-<episode>-<pid>-<8 hex>
TMP_EPISODE_RE = re.compile(rf"^{re.escape(TMP_PREFIX)}({_KIND_RE})_\d{{5}}-\d+-[0-9a-f]{{8}}$")


class DatasetError(RuntimeError):
    """A dataset or one of its episodes is missing, incomplete or inconsistent."""


def episode_name(kind: str, index: int) -> str:
    """Directory name of episode ``index`` of ``kind``: ``expert_00007``."""
    if kind not in KINDS:
        raise ValueError(f"unknown episode kind {kind!r}; known kinds: {list(KINDS)}")
    return f"{kind}_{index:05d}"


def jsonable(x):
    """``x`` with arrays, tensors and NumPy scalars turned into lists and Python numbers."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.ndarray, torch.Tensor)):
        return np.asarray(x).tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    return x


def write_json_atomic(path: Path, obj) -> None:
    """Write ``obj`` as JSON to ``path`` through a temporary file and ``os.replace``."""
    path = Path(path)
    tmp = path.with_name(f"{TMP_PREFIX}{path.name}-{uuid.uuid4().hex[:8]}")
    tmp.write_text(json.dumps(jsonable(obj), indent=1, allow_nan=True))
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
        json.dump(jsonable(info), f, indent=1, allow_nan=True)
        f.flush()
        os.fsync(f.fileno())
    os.rename(tmp, final)
    return final


@dataclasses.dataclass
class DatasetScan:
    """What lies under a dataset's ``episodes/`` directory (:func:`scan_dataset`).

    Attributes:
        episodes: name -> ``episode.json`` contents of the dataset's complete episodes.
        temporary: the writer's own temporary directories (``.tmp-<episode>-<pid>-<hex>``).
        broken: name -> reason, for directories named like an episode whose
            ``episode.json`` is missing, unreadable or names another episode.
        foreign: other entries (a user's backup copy, notes): never indexed, never deleted.
    """

    episodes: dict[str, dict] = dataclasses.field(default_factory=dict)
    temporary: list[str] = dataclasses.field(default_factory=list)
    broken: dict[str, str] = dataclasses.field(default_factory=dict)
    foreign: list[str] = dataclasses.field(default_factory=list)


def scan_dataset(root: Path) -> DatasetScan:
    """Classify every entry under ``root/episodes`` without changing anything.

    A directory is an episode of the dataset when its name is an episode name
    (:func:`episode_name`) and its ``episode.json`` is readable and records that same name,
    kind and index; so a copy (``expert_00000 copy``, or a copy renamed into another slot) is
    never indexed twice.
    """
    eps = Path(root) / EPISODES_DIR
    out = DatasetScan()
    if not eps.is_dir():
        return out
    for d in sorted(eps.iterdir()):
        m = EPISODE_RE.match(d.name)
        if d.is_dir() and TMP_EPISODE_RE.match(d.name):
            out.temporary.append(d.name)
        elif not d.is_dir() or m is None:
            out.foreign.append(d.name)
        else:
            try:
                info = read_json(d / EPISODE_FILE, f"episode {d.name}")
            except DatasetError as e:
                out.broken[d.name] = str(e)
                continue
            want = {"name": d.name, "kind": m.group(1), "index": int(m.group(2))}
            got = {k: info.get(k) for k in want} if isinstance(info, dict) else {}
            if got != want:
                out.broken[d.name] = (
                    f"episode {d.name}: its {EPISODE_FILE} records {got}, not this episode"
                )
            else:
                out.episodes[d.name] = info
    return out


def scan_episodes(root: Path) -> dict[str, dict]:
    """The dataset's complete episodes on disk: name -> ``episode.json`` contents."""
    return scan_dataset(root).episodes


def remove_temporary(root: Path) -> list[str]:
    """Delete the writer's own temporary episode directories; returns their names.

    Nothing else is deleted. Only call this while holding the dataset's
    :class:`DatasetLock` (no live writer may own one of them).
    """
    gone = scan_dataset(root).temporary
    for name in gone:
        shutil.rmtree(Path(root) / EPISODES_DIR / name)
    return gone


def quarantine(root: Path, name: str, reason: str) -> Path:
    """Move episode directory ``name`` aside into ``root/quarantine/`` (logged); returns it.

    The episode slot is then free to be collected again; the moved files are kept for
    inspection and never read by the dataset.
    """
    src = Path(root) / EPISODES_DIR / name
    qdir = Path(root) / QUARANTINE_DIR
    qdir.mkdir(exist_ok=True)
    dst = qdir / f"{name}-{time.strftime('%Y%m%dT%H%M%S')}-{uuid.uuid4().hex[:8]}"
    os.rename(src, dst)
    log.warning("%s; moved it to %s, it will be collected again", reason, dst)
    return dst


_TENSORDICT_TYPE = str(TensorDict)  # "_type" of a plain TensorDict in its meta.json
_TENSORDICT_CLASS = "tensordict:TensorDict"  # and its "_class"


def check_memmap_tree(td_dir: Path, episode: str) -> None:
    """Refuse a stored TensorDict that holds anything but plain tensors, before loading it.

    ``TensorDict.load_memmap`` unpickles non-tensor fields (``other.pickle``), imports the
    classes a ``meta.json`` names and renames leftover files, so a shared dataset could run
    code when opened. Here every ``meta.json`` under ``td_dir`` must describe a plain
    TensorDict whose entries are tensors (dtype and shape) or nested plain TensorDicts, and
    the only files are ``meta.json`` and ``*.memmap``. Nothing is unpickled or imported.

    Raises:
        DatasetError: naming the episode and the offending field or file.
    """
    td_dir = Path(td_dir)
    for p in sorted(td_dir.rglob("*")):
        if p.is_file() and p.name != "meta.json" and p.suffix != ".memmap":
            what = "a pickle file" if p.suffix in (".pickle", ".pkl") else "not a tensor file"
            raise DatasetError(
                f"episode {episode}: field file {p.relative_to(td_dir)} is {what}; datasets "
                "hold plain tensors only, refusing to load it (pickles can run code)"
            )

    def walk(d: Path, prefix: tuple[str, ...]) -> None:
        here = "/".join(prefix) or "<root>"
        try:
            meta = json.loads((d / "meta.json").read_text())
        except FileNotFoundError as e:
            raise DatasetError(f"episode {episode}: field {here} has no meta.json") from e
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise DatasetError(f"episode {episode}: meta.json of {here} is not JSON") from e
        if not isinstance(meta, dict):
            raise DatasetError(f"episode {episode}: meta.json of {here} is not an object")
        if meta.get("_type") != _TENSORDICT_TYPE or meta.get("_class", _TENSORDICT_CLASS) != (
            _TENSORDICT_CLASS
        ):
            raise DatasetError(
                f"episode {episode}: field {here} is stored as {meta.get('_type')!r}, not a "
                "plain TensorDict; refusing to load it (non-tensor data can run code)"
            )
        for key, entry in meta.items():
            if not isinstance(entry, dict):
                continue  # the TensorDict's own scalars (shape, device, format version)
            field = "/".join((*prefix, key))
            if "type" in entry:
                if entry["type"] != "TensorDict" or not (d / key).is_dir():
                    raise DatasetError(
                        f"episode {episode}: field {field} is stored as {entry['type']!r}, "
                        "not a tensor; refusing to load it (non-tensor data can run code)"
                    )
                walk(d / key, (*prefix, key))
            elif not {"dtype", "shape"} <= set(entry) or entry.get("is_nested"):
                raise DatasetError(
                    f"episode {episode}: field {field} is not a plain tensor ({entry}); "
                    "refusing to load it"
                )

    walk(td_dir, ())


def load_episode_td(td_dir: Path, episode: str) -> TensorDict:
    """Memory-map a stored episode TensorDict after :func:`check_memmap_tree`; never unpickles.

    Raises:
        DatasetError: naming the episode, for a non-tensor field or unreadable files.
    """
    check_memmap_tree(td_dir, episode)
    try:
        return TensorDict.load_memmap(td_dir, allow_pickle=False)
    except Exception as e:  # any failure to map the files means the episode is unusable
        raise DatasetError(f"episode {episode}: cannot load its memmap ({e!r})") from e


def check_values(td: TensorDict, episode: str, first_row: int = 0) -> None:
    """Raise if a floating-point field of ``td`` holds NaN, inf or ``|x| > MAX_ABS_VALUE``.

    Args:
        td: (rows, ...) TensorDict of one episode, or a window of it.
        episode: its name, for the message.
        first_row: row number of ``td``'s first row within the episode (for the message).

    Raises:
        DatasetError: naming the episode, the field and the first bad row.
    """
    for key in sorted(td.keys(include_nested=True, leaves_only=True), key=key_str):
        x = td.get(key)
        if not x.is_floating_point():
            continue
        flat = x.reshape(len(x), -1) if x.dim() else x.reshape(1, 1)  # (rows, values)
        bad = ~torch.isfinite(flat) | (flat.abs() > MAX_ABS_VALUE)
        if bad.any():
            r, c = (int(i) for i in bad.nonzero()[0])
            raise DatasetError(
                f"episode {episode}: field {key_str(key)} holds {float(flat[r, c])!r} at row "
                f"{first_row + r} (non-finite or |x| > {MAX_ABS_VALUE:g}); the episode is "
                "corrupt"
            )


def check_episode(
    root: Path, name: str, meta: dict | None = None, deep: bool = False
) -> tuple[dict, TensorDict]:
    """Validate episode ``name`` and open it (memory-mapped, read-only use).

    Args:
        root: dataset directory.
        name: episode directory name.
        meta: the dataset metadata; its ``row_keys`` (key -> shape/dtype) are checked.
        deep: also compare every file's sha256 with the one recorded at write time, and
            check that every floating-point value is finite (:func:`check_values`).

    Returns:
        (``episode.json`` contents, the (rows,) TensorDict of MemoryMappedTensors).

    Raises:
        DatasetError: naming the episode and what is wrong.
    """
    d = Path(root) / EPISODES_DIR / name
    if not d.is_dir():
        raise DatasetError(f"episode {name}: directory {d} is missing")
    check_memmap_tree(d / TD_DIR, name)  # first: a non-tensor field is named as such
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
    td = load_episode_td(d / TD_DIR, name)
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
    if deep:
        check_values(td, name)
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
    def episodes(self) -> list[TensorDict]:
        """The (rows,) memory-mapped episode TensorDicts, in index order."""
        return list(self._tds)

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


def _read_pid(fd: int) -> int | None:
    os.lseek(fd, 0, os.SEEK_SET)
    text = os.read(fd, 64).decode(errors="replace").strip()
    return int(text) if text.isdigit() else None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, owned by another user
        return True
    return True


class DatasetLock:
    """Exclusive right to write a dataset: one collection per directory at a time.

    ``root/.collect.lock`` is held with ``fcntl.flock``, which is atomic and released by the
    kernel when the holding process exits, even by ``kill -9``: a left-over lock file is
    never stale, it is simply taken. The file records the holder's pid for the error message.
    After taking the lock, the collection also waits (up to ``wait_s``) until no worker of an
    earlier collection still holds ``root/.collect.writers`` (:func:`hold_writer_lock`), so
    that orphaned workers can never write into a new run.

    Args:
        root: dataset directory (must exist).
        wait_s: s, how long to wait for live writers of an earlier run to exit.

    Raises:
        DatasetError: on enter, naming the process that holds the lock or the live writers.
    """

    def __init__(self, root: str | Path, wait_s: float = 10.0) -> None:
        self.root = Path(root)
        self.path = self.root / LOCK_FILE
        self.wait_s = wait_s
        self._fd: int | None = None

    def __enter__(self) -> DatasetLock:
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                if e.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                    os.close(fd)
                    raise
                pid = _read_pid(fd)
                os.close(fd)
                raise DatasetError(
                    f"{self.root} is being collected by process {pid} (it holds {self.path}); "
                    "wait for it to finish or stop it. The lock is released when that "
                    "process exits; only if no such process runs (a network file system "
                    f"whose locks outlive processes) delete {self.path}"
                ) from None
            # the previous holder may have unlinked the file between our open and flock
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        self._fd = fd
        try:
            self._wait_for_writers()
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def _wait_for_writers(self) -> None:
        fd = os.open(self.root / WRITERS_FILE, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            deadline = time.monotonic() + self.wait_s
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except OSError as e:
                    if e.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                        raise
                if time.monotonic() > deadline:
                    os.lseek(fd, 0, os.SEEK_SET)
                    pids = [int(x) for x in os.read(fd, 1 << 16).split() if x.isdigit()]
                    live = sorted({p for p in pids if _pid_alive(p)})
                    raise DatasetError(
                        f"worker processes of an earlier collection ({live or 'pids unknown'})"
                        f" are still writing to {self.root}; wait for them to exit or stop "
                        "them (kill PID), then rerun"
                    )
                time.sleep(0.1)
            os.ftruncate(fd, 0)  # no live writer: forget the pids of earlier runs
        finally:
            os.close(fd)  # releases the exclusive lock; this run's workers take it shared

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            self.path.unlink(missing_ok=True)
            os.close(self._fd)  # releases the flock
            self._fd = None


_WRITER_FD: int | None = None


def hold_writer_lock(root: str | Path) -> None:
    """Mark this process as a writer of ``root`` until it exits (worker processes call it).

    Takes a shared ``flock`` on ``root/.collect.writers`` and appends this pid to it; a
    later :class:`DatasetLock` waits while any such process is alive.
    """
    global _WRITER_FD
    if _WRITER_FD is not None:
        os.close(_WRITER_FD)
    fd = os.open(Path(root) / WRITERS_FILE, os.O_RDWR | os.O_CREAT | os.O_APPEND, 0o644)
    fcntl.flock(fd, fcntl.LOCK_SH)
    os.write(fd, f"{os.getpid()}\n".encode())
    _WRITER_FD = fd
