"""Read the episodes of a LeRobotDataset v3 into fixed-length arrays for scoring.

The reader goes straight to the dataset's parquet files and reads only the columns it
needs, columnar, so videos are never decoded (a dataset whose video files are missing
still scores) and a thousand-episode dataset loads in well under a second.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from lerobot_phasecure.phases import (
    NUM_PHASES,
    PhaseSegmentationError,
    bounds_from_gripper,
    bounds_from_labels,
)

DEFAULT_STATE_KEY = "observation.state"
DEFAULT_ACTION_KEY = "action"
DEFAULT_PHASE_KEY = "observation.phase"


class DatasetError(ValueError):
    """The dataset cannot be curated as asked; the message says why and what to pass."""


@dataclass(eq=False)  # compared and hashed by identity: scores are cached per batch
class EpisodeBatch:
    """Every episode of a dataset, truncated to one length, with its phase boundaries.

    Attributes:
        episode_index: (E,) the dataset's episode indices, sorted.
        states: (E, T, Ds) float32 states of the first T frames of each episode.
        actions: (E, T, Da) float32 actions.
        lengths: (E,) the episodes' original lengths (before truncation).
        bounds: (E, NUM_PHASES, 2) [start, stop) frame of each phase within the T frames.
        state_names / action_names: channel names (generated when the dataset has none).
        gripper_channel: index of the gripper channel in `states`, or None.
        fps: frames per second of the dataset.
        phase_source: "labels" or "gripper", how `bounds` were found.
    """

    episode_index: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    lengths: np.ndarray
    bounds: np.ndarray
    state_names: list[str]
    action_names: list[str]
    gripper_channel: int | None
    fps: float
    phase_source: str
    root: Path | None = None
    meta: dict = field(default_factory=dict)

    @property
    def num_episodes(self) -> int:
        return int(self.episode_index.shape[0])

    @property
    def horizon(self) -> int:
        return int(self.states.shape[1])

    def subset(self, rows: np.ndarray) -> "EpisodeBatch":
        """The episodes at positions `rows` (not episode indices)."""
        return replace(
            self,
            episode_index=self.episode_index[rows],
            states=self.states[rows],
            actions=self.actions[rows],
            lengths=self.lengths[rows],
            bounds=self.bounds[rows],
        )


def resolve_root(dataset: str | Path) -> Path:
    """The local folder of a dataset given as a folder or as a repo id in the local cache.

    Raises:
        DatasetError: when neither is a LeRobotDataset v3 folder.
    """
    path = Path(dataset).expanduser()
    candidates = [path]
    if not path.is_absolute() and "/" in str(dataset) and not path.exists():
        from lerobot.utils.constants import HF_LEROBOT_HOME

        candidates.append(Path(HF_LEROBOT_HOME) / str(dataset))
    for root in candidates:
        if (root / "meta" / "info.json").is_file():
            return root.resolve()
    tried = ", ".join(str(c) for c in candidates)
    raise DatasetError(
        f"{dataset!r} is not a LeRobotDataset: no meta/info.json under {tried}. Pass the "
        "dataset's root folder, or a repo id already downloaded to the LeRobot cache "
        "(HF_LEROBOT_HOME); nothing is downloaded at curation time."
    )


def read_info(root: Path) -> dict:
    info = json.loads((root / "meta" / "info.json").read_text())
    version = str(info.get("codebase_version", ""))
    if not version.startswith("v3"):
        raise DatasetError(
            f"{root} is a LeRobotDataset {version or 'of unknown version'}; this reader needs v3. "
            "Convert it with LeRobot's `lerobot.datasets.v30.convert_dataset_v21_to_v30`."
        )
    return info


def channel_names(info: dict, key: str) -> list[str]:
    """Flat channel names of a vector feature (LeRobot stores a list, or a dict of lists)."""
    feature = info["features"][key]
    dim = int(np.prod(feature["shape"]))
    names = feature.get("names")
    if isinstance(names, dict):
        names = [n for group in names.values() for n in (group or [])]
    if not isinstance(names, list) or len(names) != dim or not all(isinstance(n, str) for n in names):
        names = [f"{key}.{i}" for i in range(dim)]
    return names


def find_gripper_channel(names: list[str], override: int | str | None = None) -> int | None:
    """Index of the gripper channel: `override` (index or name) or the first name with 'gripper'."""
    if override is not None:
        if isinstance(override, str) and not override.lstrip("-").isdigit():
            if override not in names:
                raise DatasetError(
                    f"gripper_channel={override!r} is not a state channel. Channels: {names}."
                )
            return names.index(override)
        idx = int(override)
        if not -len(names) <= idx < len(names):
            raise DatasetError(f"gripper_channel={idx} is outside the {len(names)} state channels {names}.")
        return idx % len(names)
    hits = [i for i, n in enumerate(names) if "gripper" in n.lower()]
    return hits[0] if hits else None


def column_to_numpy(column: pa.ChunkedArray | pa.Array, width: int | None = None) -> np.ndarray:
    """A parquet column of scalars or (fixed-size) lists as a (rows, width) array
    (`width` inferred when None)."""
    array = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    if pa.types.is_list(array.type) or pa.types.is_fixed_size_list(array.type) or pa.types.is_large_list(array.type):
        values = array.flatten().to_numpy(zero_copy_only=False)
    else:
        values = array.to_numpy(zero_copy_only=False)
    return np.asarray(values).reshape(len(array), -1 if width is None else width)


def _data_files(root: Path) -> list[Path]:
    files = sorted((root / "data").glob("**/*.parquet"))
    if not files:
        raise DatasetError(f"{root} has no data parquet files under data/; it is not a complete LeRobotDataset v3.")
    return files


def load_episodes(
    dataset: str | Path,
    *,
    state_key: str = DEFAULT_STATE_KEY,
    action_key: str = DEFAULT_ACTION_KEY,
    phase_key: str | None = DEFAULT_PHASE_KEY,
    gripper_channel: int | str | None = None,
    truncate: int | None = None,
    episodes: list[int] | None = None,
) -> EpisodeBatch:
    """Load and truncate the episodes of a LeRobotDataset v3, and find their phases.

    Args:
        dataset: the dataset's root folder, or a repo id in the local LeRobot cache.
        state_key, action_key: the state and action features.
        phase_key: the per-frame phase-index feature. When the dataset has no such feature
            (or `phase_key` is None) phases come from gripper-state transitions.
        gripper_channel: index or name of the gripper channel in the state; default: the
            first channel whose name contains "gripper".
        truncate: frames kept per episode; default the shortest episode's length.
        episodes: only these episode indices (default: all).

    Raises:
        DatasetError: a missing key, NaN/inf values, an episode shorter than `truncate`,
            fewer than two episodes, or phases that cannot be found.
    """
    root = resolve_root(dataset)
    info = read_info(root)
    features = info.get("features", {})
    for role, key in (("state_key", state_key), ("action_key", action_key)):
        if key not in features:
            vector_keys = [k for k, f in features.items() if f.get("dtype") in ("float32", "float64")]
            raise DatasetError(
                f"{root} has no feature {key!r} ({role}). Pass {role}= one of: {vector_keys}."
            )
    use_labels = phase_key is not None and phase_key in features
    state_names = channel_names(info, state_key)
    action_names = channel_names(info, action_key)
    grip = find_gripper_channel(state_names, gripper_channel)

    columns = ["episode_index", "frame_index", state_key, action_key] + ([phase_key] if use_labels else [])
    tables = []
    for path in _data_files(root):
        table = pq.read_table(path, columns=columns)
        if episodes is not None:
            table = table.filter(pc.is_in(table["episode_index"], value_set=pa.array(episodes, pa.int64())))
        tables.append(table)
    table = pa.concat_tables(tables)
    if table.num_rows == 0:
        raise DatasetError(f"{root} has no frames{' for episodes ' + str(episodes) if episodes else ''}.")
    table = table.sort_by([("episode_index", "ascending"), ("frame_index", "ascending")])
    ep_col = table["episode_index"].to_numpy()
    ep_ids, starts, lengths = np.unique(ep_col, return_index=True, return_counts=True)
    if episodes is not None:
        missing = sorted(set(int(e) for e in episodes) - set(ep_ids.tolist()))
        if missing:
            raise DatasetError(f"Episodes {missing[:10]} are not in {root} (it has {len(ep_ids)} episodes).")
    if len(ep_ids) < 2:
        raise DatasetError(
            f"{root} has {len(ep_ids)} episode(s) to rank; curation needs at least two."
        )

    horizon = int(lengths.min()) if truncate is None else int(truncate)
    if horizon < 2:
        raise DatasetError(f"Truncation length {horizon} is too short; episodes need at least 2 frames.")
    short = lengths < horizon
    if short.any():
        bad = ep_ids[short][:10].tolist()
        raise DatasetError(
            f"Episodes {bad} are shorter than the truncation length {horizon} "
            f"(shortest: {int(lengths.min())} frames). Pass truncate<={int(lengths.min())} or drop those episodes."
        )
    rows = starts[:, None] + np.arange(horizon)[None, :]

    def take(key: str, width: int, dtype) -> np.ndarray:
        values = column_to_numpy(table[key], width).astype(dtype, copy=False)
        return values[rows]

    states = take(state_key, len(state_names), np.float32)
    actions = take(action_key, len(action_names), np.float32)
    for key, values in ((state_key, states), (action_key, actions)):
        finite = np.isfinite(values).all(axis=(1, 2))
        if not finite.all():
            bad = ep_ids[~finite][:10].tolist()
            raise DatasetError(
                f"{key} has NaN or inf values in episodes {bad}. Repair or drop those episodes "
                "(e.g. with --episodes) before curating."
            )

    trunc_lengths = np.full(len(ep_ids), horizon)
    if use_labels:
        labels = take(phase_key, 1, np.int64)[..., 0]
        bounds = bounds_from_labels(labels, trunc_lengths)
        source = "labels"
    else:
        if grip is None:
            raise DatasetError(
                f"{root} has no phase labels ({phase_key!r} is not a feature) and no state channel "
                f"named like 'gripper' among {state_names}, so phases cannot be found. Pass "
                "phase_key= naming a per-frame phase-index feature, or gripper_channel= naming "
                "the gripper channel of the state."
            )
        try:
            bounds = bounds_from_gripper(states[:, :, grip], trunc_lengths)
        except PhaseSegmentationError as err:
            raise DatasetError(f"{root}: {err}") from None
        source = "gripper"
    assert bounds.shape == (len(ep_ids), NUM_PHASES, 2)
    return EpisodeBatch(
        episode_index=ep_ids.astype(np.int64),
        states=states,
        actions=actions,
        lengths=lengths.astype(np.int64),
        bounds=bounds,
        state_names=state_names,
        action_names=action_names,
        gripper_channel=grip,
        fps=float(info.get("fps", 30)),
        phase_source=source,
        root=root,
        meta={"total_episodes": int(info.get("total_episodes", len(ep_ids))), "truncate": horizon},
    )
