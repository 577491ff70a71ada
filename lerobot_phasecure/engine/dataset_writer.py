"""Writing a subset of a LeRobotDataset v3's episodes as a new dataset, at disk speed.

LeRobot's `delete_episodes` re-reads the whole `meta/episodes` table once per kept
episode, so a curated copy of a large dataset costs kept x total episodes (minutes for
1,000 episodes). `write_episode_subset` writes the same dataset from the on-disk format
in one pass over the files:

- `data/`: every source data file that holds a kept episode is read once, its kept rows
  written to the same chunk/file location, with `episode_index` mapped to the new
  0-based indices (in source order), `index` renumbered from 0 in file order and
  `task_index` mapped to the new task table. Column types are the source's; the schema's
  Hugging Face metadata is what LeRobot writes (the features, without the source's
  fingerprint).
- `meta/episodes/`: one row per kept episode with its tasks, length, data file and
  `dataset_from_index`/`dataset_to_index` offsets; the per-episode statistics columns are
  taken from the source's `meta/episodes` table, read once, as `delete_episodes` takes
  them (so, as there, the statistics of `episode_index` and `index` are the source's).
- `meta/stats.json`: LeRobot's own `aggregate_stats` over the kept episodes' statistics.
- `meta/tasks.parquet`: the tasks the kept episodes use, numbered in the source's order
  (`delete_episodes` numbers them in the order of a Python `set` of strings, which
  changes from run to run; the task of every frame is the same either way).
- `meta/info.json`: the source's, with `total_episodes`, `total_frames`, `total_tasks`
  and `splits` updated (storage settings such as `chunks_size` and
  `data_files_size_in_mb` are kept; `delete_episodes` resets them to LeRobot's defaults).

`extra_features` adds (or replaces) per-frame features, given per source episode; their
per-episode statistics are computed with LeRobot's `compute_episode_stats`, as
`LeRobotDataset.save_episode` computes them when recording.

Video files are copied whole, with their `videos/*` rows of `meta/episodes` unchanged,
when every episode they hold is kept. A video file that mixes kept and dropped episodes
needs a re-encode: the writer refuses it (`VideoDatasetError`) and the caller uses
LeRobot's `delete_episodes` (see `lerobot_phasecure.engine.export`).

Of LeRobot it uses `aggregate_stats` and `compute_episode_stats`
(`lerobot.datasets.compute_stats`, in LeRobot 0.6 and 0.7), loaded so as not to import
torch (see `lerobot_stats_functions`), and, for a data layout other than the one LeRobot
records, `get_hf_features_from_features` (`lerobot.datasets.feature_utils`).
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import json
import logging
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_DIR = "meta/episodes"
EPISODES_PATH = EPISODES_DIR + "/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DEFAULT_DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DEFAULT_FEATURE_KEYS = ("timestamp", "frame_index", "episode_index", "index", "task_index")
MB = 1024**2
BATCH_ROWS = 65536  # rows read, filtered and written at a time

logger = logging.getLogger(__name__)


class VideoDatasetError(ValueError):
    """A video file of the source holds kept and dropped episodes: cutting it needs a
    re-encode, which this writer does not do."""


@dataclass
class SubsetSummary:
    """What `write_episode_subset` wrote."""

    root: Path
    num_episodes: int
    num_frames: int
    tasks: list[str]
    data_files: list[str] = field(default_factory=list)
    video_files: list[str] = field(default_factory=list)


def _read_json(path: Path) -> dict:
    with open(path) as handle:
        return json.load(handle)


def _write_json(data: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as handle:
        json.dump(data, handle, indent=4, ensure_ascii=False)


def _parse_stats_column(column: str) -> tuple[str, str] | None:
    """`stats/<feature>/<stat>` -> (feature, stat); feature names may contain '/'."""
    if not column.startswith("stats/"):
        return None
    feature, sep, stat = column[len("stats/") :].rpartition("/")
    if not sep or not feature or not stat:
        return None
    return feature, stat


def _next_chunk_file(chunk: int, file: int, chunks_size: int) -> tuple[int, int]:
    """LeRobot's rule for the next file: file index + 1, a new chunk after `chunks_size`."""
    file += 1
    if file == chunks_size:
        return chunk + 1, 0
    return chunk, file


def _read_parquet(path: Path) -> pa.Table:
    """A parquet file as one table, read batch by batch: LeRobot writes one row group per
    episode (data) or per ten (meta/episodes), and `pq.read_table` over thousands of small
    row groups takes several times the time and the memory."""
    with pq.ParquetFile(path) as handle:
        schema = handle.schema_arrow
        return pa.Table.from_batches(list(handle.iter_batches(batch_size=BATCH_ROWS)), schema=schema)


def read_episodes_table(root: Path) -> pa.Table:
    """Every `meta/episodes` parquet file of a dataset as one table, in episode order."""
    paths = sorted((Path(root) / EPISODES_DIR).glob("*/*.parquet"))
    if not paths:
        raise FileNotFoundError(f"{root} has no {EPISODES_DIR}/*/*.parquet files.")
    tables = [_read_parquet(p) for p in paths]
    table = pa.concat_tables(tables, promote_options="permissive") if len(tables) > 1 else tables[0]
    order = np.argsort(table.column("episode_index").to_numpy(), kind="stable")
    return table.take(pa.array(order))


def _list_column_to_2d(column: pa.ChunkedArray | pa.Array) -> np.ndarray:
    """A (nested) list<number> column whose rows hold one number of values each as an
    (n, values) array."""
    column = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    n = len(column)
    flat = column
    while pa.types.is_list(flat.type) or pa.types.is_large_list(flat.type) or pa.types.is_fixed_size_list(flat.type):
        flat = pc.list_flatten(flat)
    values = flat.to_numpy(zero_copy_only=False)
    if n and len(values) % n:
        raise ValueError("statistics rows of different lengths")
    return values.reshape(n, len(values) // n if n else 0)


def _episode_stats_from_table(table: pa.Table, features: dict, skip: set[str]) -> list[dict]:
    """Per-row statistics dicts {feature: {stat: array}} as `delete_episodes` builds them
    from `meta/episodes` (image and video statistics reshaped to (C, 1, 1))."""
    per_feature: dict[str, dict[str, np.ndarray]] = {}
    for name in table.column_names:
        parsed = _parse_stats_column(name)
        if parsed is None or parsed[0] in skip or parsed[0] not in features:
            continue
        feature, stat = parsed
        values = _list_column_to_2d(table.column(name))
        if features[feature]["dtype"] in ("image", "video") and stat != "count":
            values = values.reshape(len(values), -1, 1, 1)
        per_feature.setdefault(feature, {})[stat] = values
    return [
        {feature: {stat: values[i] for stat, values in stats.items()} for feature, stats in per_feature.items()}
        for i in range(table.num_rows)
    ]


def _stats_columns(stats_rows: list[dict], feature: str) -> dict[str, pa.Array]:
    """Per-episode statistics of one feature as `stats/<feature>/<stat>` columns, typed as
    LeRobot writes them (Python lists, so float -> double and count -> int64)."""
    stat_names = list(stats_rows[0][feature])
    return {
        f"stats/{feature}/{stat}": pa.array([np.asarray(row[feature][stat]).tolist() for row in stats_rows])
        for stat in stat_names
    }


def _insert_features(features: dict, extra: dict[str, dict]) -> dict:
    """`features` with `extra` replacing existing entries in place, new ones placed before
    LeRobot's default bookkeeping features (where a recorded dataset has them)."""
    out = {}
    new = {k: v for k, v in extra.items() if k not in features}
    for key, value in features.items():
        if key in DEFAULT_FEATURE_KEYS and new:
            out.update(new)
            new = {}
        out[key] = extra.get(key, value)
    out.update(new)
    return out


def _check_extra_values(name: str, info: dict, values: dict, kept: list[int], lengths: np.ndarray) -> dict:
    shape = tuple(info["shape"])
    dtype = np.dtype(info["dtype"])
    checked = {}
    for ep, length in zip(kept, lengths):
        if ep not in values:
            raise ValueError(f"Feature {name!r}: no values for kept episode {ep}.")
        arr = np.asarray(values[ep])
        if shape == (1,) and arr.ndim == 1:
            arr = arr[:, None]
        if arr.shape != (int(length), *shape):
            raise ValueError(
                f"Feature {name!r}, episode {ep}: values of shape {arr.shape}, expected {(int(length), *shape)} "
                "(one row per frame of the whole episode)."
            )
        if np.issubdtype(dtype, np.integer) and not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"Feature {name!r}, episode {ep}: integer feature given {arr.dtype} values.")
        checked[ep] = arr.astype(dtype, copy=False)
    return checked


def _output_schema(source: pa.Schema, out_features: dict, extra: set[str]) -> pa.Schema:
    """The data files' schema as LeRobot writes it: one field per non-video feature in
    info.json order, the source column's own arrow type (new features: the type of their
    dtype), and the Hugging Face `info.features` metadata without the source's fingerprint."""
    names = [k for k, f in out_features.items() if f.get("dtype") != "video"]
    hf = json.loads(source.metadata[b"huggingface"]) if source.metadata and b"huggingface" in source.metadata else None
    simple = all(tuple(out_features[k]["shape"]) == (1,) for k in extra)
    if hf is None or not simple or any(k not in hf["info"]["features"] for k in names if k not in extra):
        # Not the layout LeRobot records: build the schema with LeRobot itself (imported only
        # here: it imports torch, which a copy of a recorded layout never needs).
        from lerobot.datasets.feature_utils import get_hf_features_from_features

        built = get_hf_features_from_features(
            {k: {**v, "shape": tuple(v["shape"])} for k, v in out_features.items()}
        ).arrow_schema
        fields = [source.field(f.name) if f.name in source.names and f.name not in extra else f for f in built]
        return pa.schema(fields, metadata=built.metadata)
    hf_features = {
        k: {"dtype": out_features[k]["dtype"], "_type": "Value"} if k in extra else hf["info"]["features"][k]
        for k in names
    }
    metadata = {b"huggingface": json.dumps({"info": {"features": hf_features}}).encode()}
    fields = [
        pa.field(k, pa.from_numpy_dtype(np.dtype(out_features[k]["dtype"]))) if k in extra else source.field(k)
        for k in names
    ]
    return pa.schema(fields, metadata=metadata)


# --- LeRobot's statistics functions, without importing its torch-bound package ---------
#
# `lerobot.datasets.compute_stats` imports the whole `lerobot.datasets` package and with it
# torch: 4-5 s and some 800 MB of resident memory, most of a curated copy's cost. Its
# `aggregate_stats` and `compute_episode_stats` (for numeric features) need numpy only, so
# they are loaded from the installed LeRobot's own source file: the two functions and the
# module-level definitions they use, compiled with numpy. Any other import they name (image
# loading, for image features) binds to a stand-in that imports the real module when
# first called. Where the file cannot be read this way, or LeRobot is already imported,
# the real module is used.

_STATS_FUNCTIONS = ("aggregate_stats", "compute_episode_stats")
_PURE_MODULES = {"numpy", "math", "logging", "collections", "collections.abc", "typing", "__future__"}
_stats_cache: dict[str, object] = {}


def _lazy_attribute(module: str, name: str):
    def call(*args, **kwargs):
        return getattr(importlib.import_module(module), name)(*args, **kwargs)

    call.__name__ = name
    return call


def _load_stats_from_source(path: Path) -> dict:
    tree = ast.parse(path.read_text(), filename=str(path))
    defs: dict[str, ast.stmt] = {}
    imports: dict[str, ast.stmt] = {}
    future = [n for n in tree.body if isinstance(n, ast.ImportFrom) and n.module == "__future__"]
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            defs[node.name] = node
        elif isinstance(node, ast.Assign):
            for target in node.targets:
                if isinstance(target, ast.Name):
                    defs[target.id] = node
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            defs[node.target.id] = node
        elif isinstance(node, (ast.Import, ast.ImportFrom)) and node not in future:
            for alias in node.names:
                imports[(alias.asname or alias.name).split(".")[0]] = node
    needed, todo, used_imports = [], list(_STATS_FUNCTIONS), {}
    while todo:
        name = todo.pop()
        if name in needed:
            continue
        if name not in defs:
            raise LookupError(name)
        needed.append(name)
        for sub in ast.walk(defs[name]):
            if isinstance(sub, ast.Name) and isinstance(sub.ctx, ast.Load):
                if sub.id in defs:
                    todo.append(sub.id)
                elif sub.id in imports:
                    used_imports[sub.id] = imports[sub.id]
    namespace: dict = {"__name__": f"{__name__}._lerobot_compute_stats", "__file__": str(path)}
    for bound, node in used_imports.items():
        if isinstance(node, ast.Import):
            module = next(a.name for a in node.names if (a.asname or a.name).split(".")[0] == bound)
            if module.split(".")[0] not in _PURE_MODULES and module not in _PURE_MODULES:
                raise ImportError(module)
            exec(compile(ast.Module(body=[node], type_ignores=[]), str(path), "exec"), namespace)
        else:
            module = node.module or ""
            if node.level:
                module = "lerobot.datasets" + ("." + module if module else "")
            alias = next(a for a in node.names if (a.asname or a.name) == bound)
            if module in _PURE_MODULES:
                exec(compile(ast.Module(body=[node], type_ignores=[]), str(path), "exec"), namespace)
            else:
                namespace[bound] = _lazy_attribute(module, alias.name)
    body = future + [node for node in tree.body if any(defs.get(n) is node for n in needed)]
    exec(compile(ast.Module(body=body, type_ignores=[]), str(path), "exec"), namespace)
    return {name: namespace[name] for name in _STATS_FUNCTIONS}


def lerobot_stats_functions():
    """LeRobot's `aggregate_stats` and `compute_episode_stats` (a namespace with both, and
    `origin`: "module" when from the imported module, else the source file read)."""
    module = sys.modules.get("lerobot.datasets.compute_stats")
    if module is None and "functions" not in _stats_cache:
        try:
            spec = importlib.util.find_spec("lerobot")
            path = Path(next(iter(spec.submodule_search_locations))) / "datasets" / "compute_stats.py"
            _stats_cache["functions"] = (_load_stats_from_source(path), str(path))
        except Exception as err:  # a layout this loader does not know: import LeRobot
            logger.debug("Importing lerobot.datasets.compute_stats (%s)", err)
            _stats_cache["functions"] = None
    cached = _stats_cache.get("functions")
    if module is None and cached is not None:
        functions, path = cached
        return SimpleNamespace(**functions, origin=path)
    from lerobot.datasets import compute_stats

    return SimpleNamespace(
        aggregate_stats=compute_stats.aggregate_stats,
        compute_episode_stats=compute_stats.compute_episode_stats,
        origin="module",
    )


def _reindex_batch(
    table: pa.Table,
    rel: str,
    start: int,
    new_of_old: np.ndarray,
    new_task_of_old: np.ndarray,
    schema: pa.Schema,
    extra_flat: dict,
    offsets: np.ndarray,
    lengths: np.ndarray,
    out_features: dict,
) -> tuple[pa.Table | None, np.ndarray, np.ndarray]:
    """The kept rows of one batch of a data file, re-indexed from `start`, in `schema`
    (None when the batch holds no kept row), with their new episode and frame indices."""
    total, max_task = len(new_of_old), len(new_task_of_old) - 1
    old_ep = table.column("episode_index").to_numpy()
    new_ep = np.where((old_ep >= 0) & (old_ep < total), new_of_old[np.clip(old_ep, 0, total - 1)], -1)
    mask = new_ep >= 0
    if not mask.any():
        return None, new_ep[:0], new_ep[:0]
    if not mask.all():
        table = table.filter(pa.array(mask))
        new_ep = new_ep[mask]
    new_index = np.arange(start, start + table.num_rows, dtype=np.int64)
    old_task = table.column("task_index").to_numpy()
    if (old_task < 0).any() or (old_task > max_task).any() or (new_task_of_old[old_task] < 0).any():
        raise ValueError(f"{rel}: a kept frame has a task_index that its episode does not list.")
    replaced = {
        "episode_index": pa.array(new_ep, pa.int64()),
        "index": pa.array(new_index, pa.int64()),
        "task_index": pa.array(new_task_of_old[old_task], pa.int64()),
    }
    if extra_flat:
        frame = table.column("frame_index").to_numpy()
        if (frame < 0).any() or (frame >= lengths[new_ep]).any():
            raise ValueError(f"{rel}: frame_index outside its episode's length.")
        rows = offsets[new_ep] + frame
        for name, flat in extra_flat.items():
            values = flat[rows]
            if tuple(out_features[name]["shape"]) == (1,):
                replaced[name] = pa.array(values.reshape(-1))
            else:
                replaced[name] = pa.array(list(values))
    fields, columns = [], []
    for fld in schema:
        if fld.name in table.column_names and fld.name not in extra_flat:
            fld = table.schema.field(fld.name)
        elif fld.name not in replaced:
            raise ValueError(f"{rel} has no column {fld.name!r}.")
        column = replaced[fld.name] if fld.name in replaced else table.column(fld.name)
        fields.append(fld)
        columns.append(column if column.type == fld.type else column.cast(fld.type))
    return pa.Table.from_arrays(columns, schema=pa.schema(fields, metadata=schema.metadata)), new_ep, new_index


def write_episode_subset(
    source_root: str | Path,
    kept_episodes: list[int],
    output_dir: str | Path,
    repo_id: str | None = None,
    extra_features: dict[str, tuple[dict[int, np.ndarray], dict]] | None = None,
) -> SubsetSummary:
    """Write the episodes `kept_episodes` of the LeRobotDataset v3 at `source_root` as a new
    dataset at `output_dir` (created; it must not exist), re-indexed from 0.

    Args:
        source_root: the source dataset's root (read only).
        kept_episodes: source episode indices to keep; written in ascending order.
        output_dir: the new dataset's root.
        repo_id: the new dataset's id (v3 stores no repo id on disk; kept for logging).
        extra_features: {name: (values, feature_info)}, values = {source episode index:
            array with one row per frame of the whole episode}, feature_info as in
            info.json (`dtype`, `shape`, `names`). Replaces a feature of the same name.

    Returns:
        A `SubsetSummary`.
    """
    stats_fns = lerobot_stats_functions()
    source_root = Path(source_root)
    output_dir = Path(output_dir)
    info = _read_json(source_root / INFO_PATH)
    features = info["features"]
    video_keys = [k for k, f in features.items() if f.get("dtype") == "video"]
    if info.get("storage_format") not in (None, "parquet"):
        raise ValueError(f"{source_root} uses storage format {info['storage_format']!r}; only parquet is supported.")
    total = int(info["total_episodes"])
    kept = sorted({int(e) for e in kept_episodes})
    if not kept:
        raise ValueError("No episode to keep.")
    bad = [e for e in kept if not 0 <= e < total]
    if bad:
        raise ValueError(f"Episode indices {bad} are not in {source_root} ({total} episodes).")
    extra_features = dict(extra_features or {})
    for name in extra_features:
        if name in DEFAULT_FEATURE_KEYS:
            raise ValueError(f"Cannot replace LeRobot's own feature {name!r}.")

    # meta/episodes, read once.
    episodes = read_episodes_table(source_root)
    ep_index = episodes.column("episode_index").to_numpy()
    if len(ep_index) != total or (ep_index != np.arange(total)).any():
        raise ValueError(f"{source_root}/{EPISODES_DIR} does not list episodes 0..{total - 1} once each.")
    kept_table = episodes.take(pa.array(kept))
    lengths = kept_table.column("length").to_numpy()
    new_of_old = np.full(total, -1, dtype=np.int64)
    new_of_old[kept] = np.arange(len(kept))

    # Videos: whole files are copied; a file that mixes kept and dropped episodes needs
    # a re-encode, which is LeRobot's `delete_episodes`' job.
    video_files: list[str] = []
    kept_mask = new_of_old >= 0
    for key in video_keys:
        cols = [f"videos/{key}/chunk_index", f"videos/{key}/file_index"]
        if any(c not in episodes.column_names for c in cols) or not info.get("video_path"):
            raise VideoDatasetError(f"{source_root}: no video file locations for {key!r} in {EPISODES_DIR}.")
        chunk = episodes.column(cols[0]).to_numpy().astype(np.int64)
        fidx = episodes.column(cols[1]).to_numpy().astype(np.int64)
        file_id = chunk * (1 << 32) + fidx
        kept_files = np.unique(file_id[kept_mask])
        if np.isin(file_id[~kept_mask], kept_files).any():
            raise VideoDatasetError(
                f"{source_root}: a {key!r} video file holds kept and dropped episodes; cutting it needs "
                "a re-encode (LeRobot's delete_episodes)."
            )
        video_files += [
            info["video_path"].format(video_key=key, chunk_index=int(i >> 32), file_index=int(i & 0xFFFFFFFF))
            for i in kept_files
        ]

    # Tasks the kept episodes use, in the source's order.
    src_tasks = pd.read_parquet(source_root / TASKS_PATH)
    src_tasks.index.name = "task"
    src_task_names = {int(i): t for t, i in zip(src_tasks.index, src_tasks["task_index"])}
    used = {t for row in kept_table.column("tasks").to_pylist() for t in row}
    missing = used - set(src_task_names.values())
    if missing:
        raise ValueError(f"Episodes list tasks {sorted(missing)} absent from {TASKS_PATH}.")
    new_tasks = [t for _, t in sorted(src_task_names.items()) if t in used]
    new_task_of = {t: i for i, t in enumerate(new_tasks)}
    new_task_of_old = np.full(max(src_task_names, default=-1) + 1, -1, dtype=np.int64)
    for old, name in src_task_names.items():
        new_task_of_old[old] = new_task_of.get(name, -1)

    # Output features and the extra per-frame values, flattened for row lookup.
    out_features = _insert_features(features, {k: info_ for k, (_, info_) in extra_features.items()})
    extra_values = {
        name: _check_extra_values(name, info_, values, kept, lengths)
        for name, (values, info_) in extra_features.items()
    }
    extra_flat = {}
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    for name, per_ep in extra_values.items():
        extra_flat[name] = np.concatenate([per_ep[e] for e in kept])
    data_path = info.get("data_path") or DEFAULT_DATA_PATH
    first = data_path.format(
        chunk_index=int(kept_table.column("data/chunk_index")[0].as_py()),
        file_index=int(kept_table.column("data/file_index")[0].as_py()),
    )
    hf_schema = _output_schema(pq.read_schema(source_root / first), out_features, set(extra_features))

    output_dir.mkdir(parents=True, exist_ok=False)

    # data/: each source file holding a kept episode, once, in path order.
    chunk_col = kept_table.column("data/chunk_index").to_numpy()
    file_col = kept_table.column("data/file_index").to_numpy()
    files = sorted(
        {(int(c), int(f)) for c, f in zip(chunk_col, file_col)},
        key=lambda cf: data_path.format(chunk_index=cf[0], file_index=cf[1]),
    )
    n_new = len(kept)
    ep_from = np.full(n_new, np.iinfo(np.int64).max, dtype=np.int64)
    ep_to = np.full(n_new, -1, dtype=np.int64)
    ep_rows = np.zeros(n_new, dtype=np.int64)
    ep_chunk = np.full(n_new, -1, dtype=np.int64)
    ep_file = np.full(n_new, -1, dtype=np.int64)
    global_index = 0
    written = []
    for chunk, file in files:
        rel = data_path.format(chunk_index=chunk, file_index=file)
        writer = None
        try:
            with pq.ParquetFile(source_root / rel) as handle:
                for batch in handle.iter_batches(batch_size=BATCH_ROWS):
                    out, new_ep, new_index = _reindex_batch(
                        pa.Table.from_batches([batch]),
                        rel,
                        global_index,
                        new_of_old,
                        new_task_of_old,
                        hf_schema,
                        extra_flat,
                        offsets,
                        lengths,
                        out_features,
                    )
                    if out is None:
                        continue
                    if writer is None:
                        dst = output_dir / rel
                        dst.parent.mkdir(parents=True, exist_ok=True)
                        writer = pq.ParquetWriter(dst, out.schema, compression="snappy", use_dictionary=True)
                    writer.write_table(out)
                    np.minimum.at(ep_from, new_ep, new_index)
                    np.maximum.at(ep_to, new_ep, new_index + 1)
                    np.add.at(ep_rows, new_ep, 1)
                    present = np.unique(new_ep)
                    ep_chunk[present], ep_file[present] = chunk, file
                    global_index += out.num_rows
        finally:
            if writer is not None:
                writer.close()
        if writer is not None:
            written.append(rel)
    if (ep_rows != lengths).any():
        bad = [kept[i] for i in np.flatnonzero(ep_rows != lengths)[:5]]
        raise ValueError(f"Episodes {bad}: data rows differ from their length in {EPISODES_DIR}.")
    if ((ep_to - ep_from) != lengths).any():
        raise ValueError("An episode's rows are not contiguous in the data files.")

    for rel in video_files:
        dst = output_dir / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source_root / rel, dst)

    # Per-episode statistics: the source's columns, plus the extra features'.
    extra_stats = {
        name: [stats_fns.compute_episode_stats({name: per_ep[e]}, {name: out_features[name]})[name] for e in kept]
        for name, per_ep in extra_values.items()
    }
    columns: dict[str, pa.Array | pa.ChunkedArray] = {
        "episode_index": pa.array(np.arange(n_new), pa.int64()),
        "tasks": kept_table.column("tasks"),
        "length": kept_table.column("length"),
        "data/chunk_index": pa.array(ep_chunk, pa.int64()),
        "data/file_index": pa.array(ep_file, pa.int64()),
        "dataset_from_index": pa.array(ep_from, pa.int64()),
        "dataset_to_index": pa.array(ep_to, pa.int64()),
    }
    for key in video_keys:
        for part in ("chunk_index", "file_index", "from_timestamp", "to_timestamp"):
            columns[f"videos/{key}/{part}"] = kept_table.column(f"videos/{key}/{part}")
    # The source's statistics columns in their order; a replaced feature's new columns
    # where its old ones were, an added feature's before the next feature in info.json.
    extra_columns = {
        feature: _stats_columns([{feature: s} for s in rows], feature) for feature, rows in extra_stats.items()
    }
    position = {feature: i for i, feature in enumerate(out_features)}
    in_source = {p[0] for p in map(_parse_stats_column, kept_table.column_names) if p is not None}
    added = sorted((f for f in extra_columns if f not in in_source), key=position.get)
    for name in kept_table.column_names:
        parsed = _parse_stats_column(name)
        if parsed is None or parsed[0] not in out_features:
            continue
        feature = parsed[0]
        while added and position[added[0]] < position[feature]:
            columns.update(extra_columns.pop(added.pop(0)))
        if feature in extra_stats:
            columns.update(extra_columns.pop(feature, {}))
        else:
            columns[name] = kept_table.column(name)
    for feature_columns in extra_columns.values():
        columns.update(feature_columns)
    _write_episodes_meta(columns, output_dir, info)

    # Dataset statistics: LeRobot's aggregation of the kept episodes' statistics.
    stats_rows = _episode_stats_from_table(kept_table, out_features, skip=set(extra_stats))
    for i, row in enumerate(stats_rows):
        for feature, rows in extra_stats.items():
            row[feature] = rows[i]
    aggregated = stats_fns.aggregate_stats(stats_rows)
    ordered = {k: aggregated[k] for k in out_features if k in aggregated}
    _write_json(_serialise(ordered), output_dir / STATS_PATH)

    # Tasks and info.
    tasks_out = pd.DataFrame(
        {"task_index": np.arange(len(new_tasks), dtype=np.int64)}, index=pd.Index(new_tasks, name="task")
    )
    (output_dir / TASKS_PATH).parent.mkdir(parents=True, exist_ok=True)
    tasks_out.to_parquet(output_dir / TASKS_PATH)
    new_info = dict(info)
    new_info["features"] = out_features
    new_info["total_episodes"] = n_new
    new_info["total_frames"] = int(lengths.sum())
    new_info["total_tasks"] = len(new_tasks)
    new_info["splits"] = {"train": f"0:{n_new}"}
    _write_json(new_info, output_dir / INFO_PATH)
    logger.info(
        "Wrote %d of %d episodes (%d frames) of %s to %s%s",
        n_new,
        total,
        int(lengths.sum()),
        source_root,
        output_dir,
        f" as {repo_id}" if repo_id else "",
    )
    return SubsetSummary(output_dir, n_new, int(lengths.sum()), new_tasks, written, video_files)


def _serialise(stats: dict) -> dict:
    """Statistics as JSON lists, as LeRobot's `write_stats` writes them."""
    out = {}
    for feature, values in stats.items():
        out[feature] = {k: np.asarray(v).tolist() for k, v in values.items()}
    return out


def _write_episodes_meta(columns: dict, output_dir: Path, info: dict) -> None:
    """`meta/episodes` as parquet files of at most `data_files_size_in_mb` (by the table's
    in-memory size, which the compressed file does not exceed), chunked like LeRobot."""
    n = len(columns["episode_index"])
    table = pa.table({k: v for k, v in columns.items()})
    limit = float(info.get("data_files_size_in_mb") or 100) * MB
    chunks_size = int(info.get("chunks_size") or 1000)
    per_row = max(table.nbytes / max(n, 1), 1.0)
    rows_per_file = max(int(limit // per_row), 1)
    meta_chunk = np.zeros(n, dtype=np.int64)
    meta_file = np.zeros(n, dtype=np.int64)
    chunk, file = 0, 0
    starts = list(range(0, n, rows_per_file))
    for k, start in enumerate(starts):
        if k:
            chunk, file = _next_chunk_file(chunk, file, chunks_size)
        meta_chunk[start : start + rows_per_file] = chunk
        meta_file[start : start + rows_per_file] = file
    table = table.append_column("meta/episodes/chunk_index", pa.array(meta_chunk, pa.int64()))
    table = table.append_column("meta/episodes/file_index", pa.array(meta_file, pa.int64()))
    for start in starts:
        part = table.slice(start, rows_per_file)
        path = output_dir / EPISODES_PATH.format(chunk_index=int(meta_chunk[start]), file_index=int(meta_file[start]))
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(part, path, compression="snappy", use_dictionary=True)


__all__ = ["SubsetSummary", "VideoDatasetError", "read_episodes_table", "write_episode_subset"]
