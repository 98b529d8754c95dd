"""Our datasets in the LeRobotDataset v3.0 layout, and back (``tactic data export|import``).

LeRobot itself is not needed (it wants Python >= 3.12 and another torch): the files are
written with ``pyarrow`` and ``av`` (optional extra ``tactic[export]``). The layout::

    OUT/
      meta/info.json                        codebase_version "v3.0", fps, features, paths
      meta/stats.json                       mean/std/min/max/count/quantiles per feature
      meta/tasks.parquet                    task string (index) -> task_index
      meta/episodes/chunk-000/file-000.parquet   one row per episode: length, tasks, where
                                            its frames and video segments are, its stats
      meta/tactic_metadata.json             our metadata.json, verbatim (import reads it)
      data/chunk-000/file-000.parquet       one row per frame (= one stored row of ours)
      videos/observation.images.rgb/chunk-000/file-000.mp4   (and depth, proximity,
                                            segmentation): the file's episodes back to back

One frame is one stored row (:mod:`tactic.data.schema`): the observation ``o_t``, the
command ``a_t`` executed after it, the per-step flags of ``o_t``; the last frame of an episode
has ``next.done`` and a zero action that was never executed. Feature names
(:data:`FEATURES`) are documented in ``docs/interop.md``.

Videos: H.264 (``libx264``) at the control rate. RGB is ``yuv420p`` at ``crf`` (lossy, the
usual LeRobot trade); the single-channel images are coded losslessly (QP 0, full range) as the
luma of a ``yuv420p`` stream: depth as ``round(255 * depth / depth_max)`` (``depth_max`` in the
feature's ``info``, m; 0 where nothing was hit), the proximity mask as ``round(255 * M)``,
segmentation ids times :data:`SEG_SCALE`. Decoded as grey they give the values back to within
the 8-bit quantisation (depth ``depth_max / 510`` m, mask ``1 / 510``; ids exactly).

Examples:
    >>> from tactic.data.lerobot import feature_name
    >>> from tactic import keys
    >>> feature_name(keys.TACTILE)
    'observation.tactile'
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from tactic import keys
from tactic.data.schema import IMAGE_KEYS, PROGRESS, PROGRESS_NAMES
from tactic.data.storage import (
    FORMAT_VERSION,
    META_FILE,
    STATS_FILE,
    DatasetError,
    EpisodeStore,
    episode_name,
    key_str,
    row_spec,
    write_episode,
    write_index,
    write_json_atomic,
)

log = logging.getLogger(__name__)

CODEBASE_VERSION = "v3.0"
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE + ".mp4"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE + ".parquet"
TASKS_PATH = "meta/tasks.parquet"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TACTIC_META_PATH = "meta/tactic_metadata.json"
CHUNKS_SIZE = 1000  # files per chunk directory (LeRobot's default)
SEG_SCALE = 127  # segmentation id -> grey level (0, 127, 254): visible, and exact on decode
QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}

# the vector features: LeRobot name -> (our keys concatenated in this order, dtype)
STATE = "observation.state"  # (2n,) [q rad, qd rad/s]
GOAL = "observation.goal"  # (3 + 4 + n,) [goal ee_pos m, ee_quat (w, x, y, z), goal q rad]
VECTORS: dict[str, tuple[tuple, str]] = {
    STATE: ((keys.Q, keys.QD), "float32"),
    "observation.tactile": ((keys.TACTILE,), "float32"),
    "observation.ee_pos": ((keys.EE_POS,), "float32"),
    "observation.ee_quat": ((keys.EE_QUAT,), "float32"),
    GOAL: ((keys.GOAL_POS, keys.GOAL_QUAT, keys.GOAL_Q), "float32"),
    "action": ((keys.ACTION,), "float32"),
    "next.done": ((keys.DONE,), "bool"),
    "next.terminated": ((keys.TERMINATED,), "bool"),
    "next.truncated": ((keys.TRUNCATED,), "bool"),
    "info.success": ((keys.SUCCESS,), "bool"),
    "info.force_violation": ((keys.FORCE_VIOLATION,), "bool"),
    "info.action_clipped": ((keys.ACTION_CLIPPED,), "bool"),
    "info.goal_distance": ((keys.GOAL_DIST,), "float32"),
    "info.unsensed_force": ((keys.UNSENSED_FORCE,), "float32"),
    "info.progress": ((PROGRESS,), "float32"),
}
VIDEOS: dict[str, tuple] = {
    "observation.images.rgb": keys.RGB,
    "observation.images.depth": keys.DEPTH,
    "observation.images.proximity": keys.PROXIMITY,
    "observation.images.segmentation": keys.SEGMENTATION,
}
INDEX_FEATURES = ("timestamp", "frame_index", "episode_index", "index", "task_index")
FEATURES = (*VECTORS, *VIDEOS, *INDEX_FEATURES)


def feature_name(key: str | tuple[str, ...]) -> str:
    """The LeRobot feature that holds our ``key`` (alone or concatenated with others)."""
    for name, (ks, _) in VECTORS.items():
        if key in ks:
            return name
    for name, k in VIDEOS.items():
        if k == key:
            return name
    raise KeyError(f"{key!r} is not exported; exported keys: {[*VECTORS, *VIDEOS]}")


def _need(module: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise ImportError(
            f"the LeRobot export needs {module!r} ({e}); pip install 'tactic[export]'"
        ) from e


def _names(meta: dict, ks: tuple, sizes: list[int]) -> list[str]:
    """Per-element names of a vector feature built from ``ks`` (sizes from the data)."""
    joints = meta.get("robot", {}).get("joint_names") or [f"joint_{i}" for i in range(64)]
    per_key = {
        keys.Q: [f"q.{j}" for j in joints],
        keys.QD: [f"qd.{j}" for j in joints],
        keys.GOAL_Q: [f"goal_q.{j}" for j in joints],
        keys.ACTION: [f"qd_cmd.{j}" for j in joints],
        keys.EE_POS: ["x", "y", "z"],
        keys.GOAL_POS: ["goal_x", "goal_y", "goal_z"],
        keys.EE_QUAT: ["qw", "qx", "qy", "qz"],
        keys.GOAL_QUAT: ["goal_qw", "goal_qx", "goal_qy", "goal_qz"],
        PROGRESS: list(PROGRESS_NAMES),
    }
    out = []
    for k, n in zip(ks, sizes, strict=True):
        names = per_key.get(k)
        if k == keys.TACTILE:
            names = [f"taxel_{i:03d}" for i in range(n)]
        if names is None or len(names) < n:
            names = [f"{k[-1] if isinstance(k, tuple) else k}_{i}" for i in range(n)]
        out += names[:n]
    return out


def _vector(td: TensorDict, ks: tuple, dtype: str) -> np.ndarray:
    """(rows, d) concatenation of ``ks`` of an episode."""
    parts = [np.asarray(td.get(k)).reshape(td.batch_size[0], -1) for k in ks]
    return np.concatenate(parts, axis=1).astype(dtype)


def _grey(key: tuple, x: np.ndarray, depth_max: float) -> np.ndarray:
    """(T, H, W) uint8 grey levels of a single-channel image stream (see module doc)."""
    if key == keys.DEPTH:
        return np.clip(np.rint(x / depth_max * 255.0), 0, 255).astype(np.uint8)
    if key == keys.PROXIMITY:
        return np.clip(np.rint(x * 255.0), 0, 255).astype(np.uint8)
    if key == keys.SEGMENTATION:
        return (x.astype(np.int64) * SEG_SCALE).astype(np.uint8)
    raise KeyError(key)


def _ungrey(key: tuple, g: np.ndarray, depth_max: float) -> np.ndarray:
    if key == keys.DEPTH:
        return (g.astype(np.float32) * np.float32(depth_max / 255.0)).astype(np.float32)
    if key == keys.PROXIMITY:
        return g.astype(np.float32) / np.float32(255.0)
    if key == keys.SEGMENTATION:
        return np.rint(g.astype(np.float32) / SEG_SCALE).astype(np.uint8)
    raise KeyError(key)


class _VideoWriter:
    """One mp4 of one camera feature; frames appended episode after episode."""

    def __init__(self, path: Path, fps: int, height: int, width: int, rgb: bool, crf: int):
        av = _need("av")
        path.parent.mkdir(parents=True, exist_ok=True)
        self.rgb, self.frames = rgb, 0
        self.container = av.open(str(path), "w")
        s = self.container.add_stream("libx264", rate=fps)
        # RGB at crf 0: 4:4:4 and QP 0, off only by the RGB <-> YUV rounding
        s.width, s.height = width, height
        s.pix_fmt = "yuv444p" if rgb and crf == 0 else "yuv420p"
        # grey streams: lossless (QP 0) and full range, so grey level v decodes as v
        # no B-frames and an IDR frame at each episode start: an episode's segment decodes
        # (and seeks) on its own, without the frames of the episode before it
        quality = {"crf": str(crf)} if rgb and crf else {"qp": "0"}
        s.options = {"bf": "0", "forced-idr": "1", **quality}
        if not rgb:
            s.codec_context.color_range = 2  # JPEG / full range
        self.stream, self._av = s, av

    def add(self, frames: np.ndarray) -> None:
        """(T, H, W, 3) uint8 RGB or (T, H, W) uint8 grey frames: one episode."""
        for i, img in enumerate(frames):
            if self.rgb:
                fr = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
            else:
                h, w = img.shape
                planes = np.full((h * 3 // 2, w), 128, dtype=np.uint8)
                planes[:h] = img
                fr = self._av.VideoFrame.from_ndarray(planes, format="yuv420p")
                fr.color_range = 2
            fr.pts = self.frames
            if i == 0:
                fr.pict_type = self._av.video.frame.PictureType.I
            self.frames += 1
            for packet in self.stream.encode(fr):
                self.container.mux(packet)

    def close(self) -> None:
        for packet in self.stream.encode():
            self.container.mux(packet)
        self.container.close()


def decode_video(path: str | Path, rgb: bool) -> np.ndarray:
    """All frames of an mp4: (T, H, W, 3) uint8 RGB, or (T, H, W) uint8 grey (luma)."""
    av = _need("av")
    out = []
    with av.open(str(path)) as c:
        for fr in c.decode(video=0):
            out.append(fr.to_ndarray(format="rgb24" if rgb else "gray"))
    return np.stack(out) if out else np.zeros((0, 0, 0), np.uint8)


def feature_stats(x: np.ndarray, axis: tuple[int, ...] = (0,)) -> dict[str, list | int]:
    """min/max/mean/std (population)/count/quantiles of ``x`` over ``axis`` (float64 math)."""
    x64 = np.asarray(x, dtype=np.float64)
    st = {
        "min": x64.min(axis), "max": x64.max(axis), "mean": x64.mean(axis),
        "std": x64.std(axis), "count": np.array([x.shape[0]]),
    }  # fmt: skip
    for name, q in QUANTILES.items():
        st[name] = np.quantile(x64, q, axis=axis)
    return {k: np.asarray(v).tolist() for k, v in st.items()}


def _image_stats(x01: np.ndarray) -> dict:
    """Per-channel stats of (T, H, W, C) images in [0, 1], shaped (C, 1, 1) as LeRobot's."""
    st = feature_stats(x01, axis=(0, 1, 2))
    return {
        k: (v if k == "count" else [[[c]] for c in v]) for k, v in st.items()
    }


class _Stats:
    """Streaming exact mean/std/min/max plus a bounded sample for the quantiles."""

    def __init__(self) -> None:
        self.n, self.s, self.s2, self.lo, self.hi, self.sample = 0, 0.0, 0.0, None, None, []

    def add(self, x: np.ndarray) -> None:  # (rows, d) or (T, H, W, C)
        axis = tuple(range(x.ndim - 1))
        x64 = x.astype(np.float64)
        self.n += int(np.prod([x.shape[a] for a in axis]))
        self.s = self.s + x64.sum(axis)
        self.s2 = self.s2 + (x64 * x64).sum(axis)
        lo, hi = x64.min(axis), x64.max(axis)
        self.lo = lo if self.lo is None else np.minimum(self.lo, lo)
        self.hi = hi if self.hi is None else np.maximum(self.hi, hi)
        flat = x64.reshape(-1, x.shape[-1])
        step = max(1, len(flat) // 4096)  # quantiles from an even subsample per episode
        self.sample.append(flat[::step])

    def result(self, frames: int, image: bool) -> dict:
        mean = self.s / self.n
        std = np.sqrt(np.maximum(self.s2 / self.n - mean * mean, 0.0))
        sample = np.concatenate(self.sample)
        st = {"min": self.lo, "max": self.hi, "mean": mean, "std": std}
        for name, q in QUANTILES.items():
            st[name] = np.quantile(sample, q, axis=0)
        out = {k: np.asarray(v).tolist() for k, v in st.items()}
        if image:
            out = {k: [[[c]] for c in v] for k, v in out.items()}
        out["count"] = [frames]
        return out


@dataclass
class ExportResult:
    """What :func:`export_lerobot` wrote: ``root``, episodes, frames and the files."""

    root: Path
    episodes: int
    frames: int
    files: list[Path]


def _task_text(meta: dict, kind: str) -> str:
    what = "expert demonstration" if kind == "expert" else "random play"
    return f"{meta.get('task', 'unknown task')}: {what}"


def export_lerobot(
    dataset: str | Path,
    out: str | Path,
    episodes_per_file: int = 100,
    crf: int = 18,
    progress: Callable[[int, int], None] | None = None,
) -> ExportResult:
    """Write ``dataset`` (our layout) to ``out`` in the LeRobotDataset v3.0 layout.

    Args:
        dataset: one of our datasets (:class:`~tactic.data.storage.EpisodeStore`).
        out: the new LeRobot dataset directory (must not exist or be empty).
        episodes_per_file: episodes per data parquet / mp4 file.
        crf: H.264 quality of the RGB video (0 lossless .. 51; 18 is visually lossless).
        progress: ``progress(done, total)`` after each episode.

    Raises:
        FileExistsError: ``out`` holds files.
        DatasetError: ``dataset`` is not a valid dataset.
    """
    pa, pq = _need("pyarrow"), _need("pyarrow.parquet")
    store = EpisodeStore(dataset)
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"{out} exists and is not empty; choose a new directory")
    meta = store.meta
    fps_f = float(meta["control"]["rate_hz"])
    fps = round(fps_f)
    if abs(fps - fps_f) > 1e-6:
        raise ValueError(f"LeRobot needs an integer fps; the dataset runs at {fps_f} Hz")
    if not len(store):
        raise DatasetError(f"dataset {dataset} has no episodes")
    first = store[0]
    have = set(first.keys(include_nested=True, leaves_only=True))
    videos = {n: k for n, k in VIDEOS.items() if k in have}
    depth_max = 1.0
    if keys.DEPTH in have:  # one scale for the whole dataset, rounded up to 0.1 m
        depth_max = max(float(td.get(keys.DEPTH).max()) for td in store.episodes)
        depth_max = max(math.ceil(depth_max * 10.0) / 10.0, 0.1)

    features: dict[str, dict] = {}
    for name, (ks, dtype) in VECTORS.items():
        sizes = [int(np.prod(first.get(k).shape[1:])) for k in ks]
        features[name] = {"dtype": dtype, "shape": [sum(sizes)], "names": _names(meta, ks, sizes)}
    for name, k in videos.items():
        H, W = first.get(k).shape[1:3]
        c = 3 if k == keys.RGB else 1
        info = {
            "video.height": H, "video.width": W, "video.codec": "h264",
            "video.pix_fmt": "yuv444p" if c == 3 and crf == 0 else "yuv420p",
            "video.is_depth_map": k == keys.DEPTH,
            "video.fps": fps, "video.channels": c, "has_audio": False,
            "tactic.encoding": f"rgb24, crf {crf}" if c == 3 else "luma, lossless, full range",
        }  # fmt: skip
        if k == keys.DEPTH:
            info["tactic.depth_max_m"] = depth_max
        if k == keys.SEGMENTATION:
            info["tactic.seg_scale"] = SEG_SCALE
        features[name] = {"dtype": "video", "shape": [H, W, c],
                          "names": ["height", "width", "channels"], "info": info}  # fmt: skip
    for name in INDEX_FEATURES:
        dt = "float32" if name == "timestamp" else "int64"
        features[name] = {"dtype": dt, "shape": [1], "names": None}

    kinds = [e["kind"] for e in store.entries]
    tasks = list(dict.fromkeys(_task_text(meta, k) for k in kinds))
    stats = {n: _Stats() for n in [*VECTORS, *videos]}
    ep_rows: list[dict] = []
    files: list[Path] = []
    writers: dict[str, _VideoWriter] = {}
    table_parts: list = []
    index = 0
    current: tuple[int, int] | None = None

    def flush(loc: tuple[int, int]) -> None:
        path = out / DATA_PATH.format(chunk_index=loc[0], file_index=loc[1])
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.concat_tables(table_parts), path)
        files.append(path)
        table_parts.clear()
        for name, w in writers.items():
            w.close()
            files.append(out / VIDEO_PATH.format(video_key=name, chunk_index=loc[0],
                                                 file_index=loc[1]))  # fmt: skip
        writers.clear()

    for e, (entry, td) in enumerate(zip(store.entries, store.episodes, strict=True)):
        file_no = e // episodes_per_file
        loc = (file_no // CHUNKS_SIZE, file_no % CHUNKS_SIZE)
        if current is not None and loc != current:
            flush(current)
        current = loc
        T = int(td.batch_size[0])
        cols = {
            "episode_index": pa.array(np.full(T, e, np.int64)),
            "frame_index": pa.array(np.arange(T, dtype=np.int64)),
            "timestamp": pa.array((np.arange(T) / fps).astype(np.float32)),
            "index": pa.array(np.arange(index, index + T, dtype=np.int64)),
            "task_index": pa.array(np.full(T, tasks.index(_task_text(meta, entry["kind"])),
                                           np.int64)),  # fmt: skip
        }
        row: dict = {"episode_index": e, "tasks": [_task_text(meta, entry["kind"])], "length": T}
        for name, (ks, dtype) in VECTORS.items():
            x = _vector(td, ks, dtype)
            cols[name] = pa.FixedSizeListArray.from_arrays(pa.array(x.reshape(-1)), x.shape[1])
            stats[name].add(x)
            for s, v in feature_stats(x).items():
                row[f"stats/{name}/{s}"] = v
        table_parts.append(pa.table(cols))
        row.update({"data/chunk_index": loc[0], "data/file_index": loc[1],
                    "dataset_from_index": index, "dataset_to_index": index + T})  # fmt: skip
        for name, k in videos.items():
            x = np.asarray(td.get(k))
            if name not in writers:
                H, W = x.shape[1:3]
                path = out / VIDEO_PATH.format(video_key=name, chunk_index=loc[0],
                                               file_index=loc[1])  # fmt: skip
                writers[name] = _VideoWriter(path, fps, H, W, k == keys.RGB, crf)
            w = writers[name]
            start = w.frames
            frames = x if k == keys.RGB else _grey(k, x, depth_max)
            w.add(frames)
            x01 = (frames if frames.ndim == 4 else frames[..., None]).astype(np.float64) / 255.0
            stats[name].add(x01)
            for s, v in _image_stats(x01).items():
                row[f"stats/{name}/{s}"] = v
            row.update({f"videos/{name}/chunk_index": loc[0], f"videos/{name}/file_index": loc[1],
                        f"videos/{name}/from_timestamp": start / fps,
                        f"videos/{name}/to_timestamp": (start + T) / fps})  # fmt: skip
        row.update({"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
                    "tactic.name": entry["name"], "tactic.kind": entry["kind"],
                    "tactic.seed": int(entry.get("seed", -1)),
                    "tactic.success": bool(entry.get("success", False))})  # fmt: skip
        ep_rows.append(row)
        index += T
        if progress:
            progress(e + 1, len(store))
    flush(current)

    ep_path = out / EPISODES_PATH.format(chunk_index=0, file_index=0)
    ep_path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(ep_rows), ep_path)
    _write_tasks(out / TASKS_PATH, tasks)
    n_files = (len(store) - 1) // episodes_per_file + 1
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": meta.get("robot", {}).get("name"),
        "total_episodes": len(store),
        "total_frames": index,
        "total_tasks": len(tasks),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": fps,
        "splits": {"train": f"0:{len(store)}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if videos else None,
        "features": features,
        "tactic": {"source": str(Path(dataset).resolve()), "episodes_per_file": episodes_per_file,
                   "files": n_files, "format_version": meta.get("format_version")},
    }  # fmt: skip
    write_json_atomic(out / INFO_PATH, info)
    write_json_atomic(
        out / STATS_PATH,
        {n: s.result(index, n in videos) for n, s in stats.items()},
    )
    write_json_atomic(out / TACTIC_META_PATH, meta)
    files += [ep_path, out / TASKS_PATH, out / INFO_PATH, out / STATS_PATH, out / TACTIC_META_PATH]
    return ExportResult(out, len(store), index, files)


def _write_tasks(path: Path, tasks: list[str]) -> None:
    """``tasks.parquet`` as pandas writes a frame indexed by ``task`` (LeRobot reads it so)."""
    pa, pq = _need("pyarrow"), _need("pyarrow.parquet")
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": None},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": None},
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }  # fmt: skip
    table = pa.table(
        {"task_index": pa.array(range(len(tasks)), pa.int64()), "task": pa.array(tasks)}
    ).replace_schema_metadata({"pandas": json.dumps(pandas_meta)})
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)


def read_frames(root: str | Path) -> dict[str, np.ndarray]:
    """Every frame of a LeRobot v3 dataset's data files: feature -> (frames, d) array."""
    pa, pq = _need("pyarrow"), _need("pyarrow.parquet")
    root = Path(root)
    tables = [pq.read_table(p) for p in sorted((root / "data").glob("chunk-*/file-*.parquet"))]
    if not tables:
        raise DatasetError(f"{root}: no data/chunk-*/file-*.parquet")
    out: dict[str, list] = {}
    for t in tables:
        for name in t.column_names:
            col = t.column(name).combine_chunks()
            if pa.types.is_fixed_size_list(col.type):
                x = col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), -1)
            else:
                x = col.to_numpy(zero_copy_only=False)
            out.setdefault(name, []).append(x)
    return {k: np.concatenate(v) for k, v in out.items()}


def import_lerobot(src: str | Path, dataset: str | Path) -> Path:
    """Read a LeRobot v3 dataset written by :func:`export_lerobot` into our layout.

    Vector features come back bit for bit; images within their video coding (see the
    module doc). Only datasets with our feature names can be read: the row keys of our
    layout (:data:`tactic.data.schema.ROW_KEYS`) have no counterpart in another robot's
    features.

    Raises:
        DatasetError: ``src`` is not such a dataset; FileExistsError: ``dataset`` exists.
    """
    pq = _need("pyarrow.parquet")
    from tactic.data.stats import write_stats

    src, dataset = Path(src), Path(dataset)
    try:
        info = json.loads((src / INFO_PATH).read_text())
    except FileNotFoundError as e:
        raise DatasetError(f"{src}: {INFO_PATH} is missing; not a LeRobot dataset") from e
    if info.get("codebase_version") != CODEBASE_VERSION:
        raise DatasetError(
            f"{src}: codebase_version {info.get('codebase_version')!r}, this reads "
            f"{CODEBASE_VERSION}"
        )
    missing = [n for n in VECTORS if n not in info["features"]]
    if missing:
        raise DatasetError(
            f"{src}: features {missing} are missing; only datasets exported by "
            "`tactic data export --format lerobot` can be imported"
        )
    if dataset.exists() and any(dataset.iterdir()):
        raise FileExistsError(f"{dataset} exists and is not empty; choose a new directory")
    fps = info["fps"]
    frames = read_frames(src)
    eps = pq.read_table(src / EPISODES_PATH.format(chunk_index=0, file_index=0)).to_pylist()
    meta_path = src / TACTIC_META_PATH
    if not meta_path.is_file():
        raise DatasetError(
            f"{src}: {TACTIC_META_PATH} is missing; only datasets exported by "
            "`tactic data export --format lerobot` can be imported"
        )
    meta = json.loads(meta_path.read_text())
    videos = {n: k for n, k in VIDEOS.items() if n in info["features"]}
    decoded: dict[tuple[str, int, int], np.ndarray] = {}

    def video(name: str, ep: dict) -> np.ndarray:
        loc = (name, ep[f"videos/{name}/chunk_index"], ep[f"videos/{name}/file_index"])
        if loc not in decoded:
            path = src / info["video_path"].format(video_key=name, chunk_index=loc[1],
                                                   file_index=loc[2])  # fmt: skip
            decoded[loc] = decode_video(path, rgb=videos[name] == keys.RGB)
        a = round(ep[f"videos/{name}/from_timestamp"] * fps)
        return decoded[loc][a : a + ep["length"]]

    counts: dict[str, int] = {}
    infos: dict[str, dict] = {}
    first = None
    for ep in eps:
        sel = frames["episode_index"] == ep["episode_index"]
        order = np.argsort(frames["frame_index"][sel], kind="stable")
        td = TensorDict({}, batch_size=[int(sel.sum())])
        for name, (ks, _) in VECTORS.items():
            x = frames[name][sel][order]
            at = 0
            for k in ks:
                n = int(np.prod(meta["row_keys"][key_str(k)]["shape"]))
                td.set(k, torch.as_tensor(np.ascontiguousarray(x[:, at : at + n])))
                at += n
        for name, k in videos.items():
            v = video(name, ep)
            if k != keys.RGB:
                ft = info["features"][name]["info"]
                v = _ungrey(k, v, ft.get("tactic.depth_max_m", 1.0))
            td.set(k, torch.as_tensor(np.ascontiguousarray(v)))
        kind = ep.get("tactic.kind", "expert")
        idx = counts.get(kind, 0)
        counts[kind] = idx + 1
        name = episode_name(kind, idx)
        einfo = {"kind": kind, "index": idx, "seed": ep.get("tactic.seed", -1), "attempt": 0,
                 "driver": "lerobot-import", "success": bool(ep.get("tactic.success", False)),
                 "source": {"lerobot": str(src.resolve()), "episode_index": ep["episode_index"]}}
        write_episode(dataset, name, td, einfo)
        infos[name] = {**einfo, "name": name, "rows": int(td.batch_size[0])}
        first = first if first is not None else td
    meta = {**meta, "format_version": FORMAT_VERSION, "row_keys": row_spec(first),
            "imported_from": str(src.resolve())}  # fmt: skip
    write_json_atomic(dataset / META_FILE, meta)
    write_index(dataset, infos)
    write_stats(dataset)
    log.info("imported %d episodes into %s (%s written)", len(infos), dataset, STATS_FILE)
    return dataset


__all__ = [
    "CODEBASE_VERSION", "FEATURES", "IMAGE_KEYS", "VECTORS", "VIDEOS", "ExportResult",
    "decode_video", "export_lerobot", "feature_name", "feature_stats", "import_lerobot",
    "read_frames",
]  # fmt: skip
