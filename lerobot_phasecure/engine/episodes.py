"""Read the episodes of a LeRobotDataset v3 into fixed-length arrays for scoring.

The reader goes straight to the dataset's parquet files and reads only the columns it
needs, columnar, so videos are never decoded (a dataset whose video files are missing
still scores) and a thousand-episode dataset loads in well under a second.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from lerobot_phasecure.engine import settings
from lerobot_phasecure.engine.errors import UsageError
from lerobot_phasecure.engine.phases import NUM_PHASES, PHASE_KEY, bounds_from_labels, segment_gripper

log = logging.getLogger(__name__)

DEFAULT_STATE_KEY = settings.STATE_KEY
DEFAULT_ACTION_KEY = settings.ACTION_KEY
DEFAULT_PHASE_KEY = PHASE_KEY


class DatasetError(UsageError):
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
        gripper_channel: index of the gripper channel in `states`, or None (no gripper,
            or a gripper read from the action).
        fps: frames per second of the dataset.
        phase_source: "labels", "gripper" or "none", how `bounds` were found.
        gripper: (E, T) float32 gripper reading (from the state, or from the action when
            the state has none), or None.
        gripper_name: the gripper channel's name, "state:NAME" or "action:NAME", or None.
        unsegmented: (E,) why an episode's phases could not be found ("" when found).
        events: (E, 2) frames of grasp and release found in the whole (untruncated)
            episode, -1 where none (with phase labels: the LIFT start, and -1).
        full_bounds: (E, NUM_PHASES, 2) phase boundaries over the whole episode, for
            writing per-frame phase labels.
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
    gripper: np.ndarray | None = None
    gripper_name: str | None = None
    unsegmented: np.ndarray | None = None
    events: np.ndarray | None = None
    full_bounds: np.ndarray | None = None
    gripper_full: list[np.ndarray] | None = None  # each episode's whole gripper signal

    def __post_init__(self) -> None:
        num = self.episode_index.shape[0]
        if self.unsegmented is None:
            self.unsegmented = np.full(num, "", dtype=object)
        if self.events is None:
            self.events = np.column_stack([self.bounds[:, 2, 0], np.full(num, -1)]).astype(np.int64)
        if self.full_bounds is None:
            self.full_bounds = self.bounds.copy()
        if self.gripper is None and self.gripper_channel is not None:
            self.gripper = self.states[:, :, self.gripper_channel]
            self.gripper_name = self.gripper_name or f"state:{self.state_names[self.gripper_channel]}"

    @property
    def segmented(self) -> np.ndarray:
        """(E,) whether each episode's phases were found."""
        return self.unsegmented == ""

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
            gripper=None if self.gripper is None else self.gripper[rows],
            unsegmented=self.unsegmented[rows],
            events=self.events[rows],
            full_bounds=self.full_bounds[rows],
            gripper_full=None
            if self.gripper_full is None
            else [self.gripper_full[i] for i in np.arange(self.num_episodes)[rows]],
        )


def resolve_root(dataset: str | Path) -> Path:
    """The local folder of a dataset given as a folder or as a repo id in the local cache.

    Raises:
        DatasetError: when neither is a LeRobotDataset v3 folder.
    """
    path = Path(dataset).expanduser()
    candidates = [path]
    if not path.is_absolute() and "/" in str(dataset) and not path.exists():
        # LeRobot (and draccus) only for a hub id: reading a local dataset does not need it.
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


def gripper_candidates(names: list[str]) -> list[int]:
    """Indices of the channels named like a gripper."""
    return [i for i, n in enumerate(names) if "gripper" in n.lower()]


def find_gripper_channel(names: list[str], override: int | str | None = None) -> int | None:
    """Index of the gripper channel: `override` (index or name) or the first name with 'gripper'."""
    if override is not None:
        if isinstance(override, str) and not override.lstrip("-").isdigit():
            if override not in names:
                raise DatasetError(f"gripper_channel={override!r} is not a channel. Channels: {names}.")
            return names.index(override)
        idx = int(override)
        if not -len(names) <= idx < len(names):
            raise DatasetError(f"gripper_channel={idx} is outside the {len(names)} state channels {names}.")
        return idx % len(names)
    hits = gripper_candidates(names)
    return hits[0] if hits else None


def locate_gripper(
    state_names: list[str], action_names: list[str], override: int | str | None = None
) -> tuple[str | None, int | None]:
    """Where the gripper reading is: ("state" | "action" | None, channel index).

    `override` names a channel of the state, or of the action when the state has no channel
    of that name; an index is a state channel. Without it, the first state channel named
    like 'gripper', else the first such action channel. When several channels are named
    like a gripper (a bimanual arm), the first is used and the choice is logged with how
    to choose another.
    """
    if override is not None:
        if isinstance(override, str) and not override.lstrip("-").isdigit() and override not in state_names:
            if override in action_names:
                return "action", action_names.index(override)
            raise DatasetError(
                f"gripper_channel={override!r} is neither a state nor an action channel. State channels: "
                f"{state_names}; action channels: {action_names}."
            )
        return "state", find_gripper_channel(state_names, override)
    for source, names in (("state", state_names), ("action", action_names)):
        hits = gripper_candidates(names)
        if hits:
            if len(hits) > 1:
                log.warning(
                    "%d %s channels are named like a gripper (%s); phases come from %r. Choose another "
                    "with --dataset.gripper_channel=NAME.",
                    len(hits),
                    source,
                    ", ".join(names[i] for i in hits),
                    names[hits[0]],
                )
            elif source == "action":
                log.info("The state has no gripper channel; the gripper is read from the action's %r.", names[hits[0]])
            return source, hits[0]
    return None, None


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


def read_frames(root: Path, columns: list[str], episodes=None) -> tuple[pa.Table, set[int]]:
    """The `columns` of the frames of `episodes` (every episode when None) from the dataset's
    data parquet files, read columnar and filtered file by file, unsorted; and the episode
    indices the files hold (only collected when `episodes` is given)."""
    tables = []
    available: set[int] = set()
    wanted = None if episodes is None else pa.array(sorted({int(e) for e in episodes}), pa.int64())
    for path in _data_files(root):
        table = pq.read_table(path, columns=columns)
        if wanted is not None:
            available.update(pc.unique(table["episode_index"]).to_pylist())
            table = table.filter(pc.is_in(table["episode_index"], value_set=wanted))
        tables.append(table)
    return pa.concat_tables(tables), available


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
        gripper_channel: index or name of the gripper channel in the state (or a name in
            the action); default: the first state channel whose name contains "gripper",
            else the first such action channel.
        truncate: frames kept per episode; default the shortest episode's length.
        episodes: only these episode indices (default: all).

    Raises:
        DatasetError: a missing key, NaN/inf values, an episode shorter than `truncate`,
            or fewer than two episodes. An episode whose phases cannot be found is not an
            error: `unsegmented` says why, and the curator ranks it last in every phase.
    """
    root = resolve_root(dataset)
    info = read_info(root)
    features = info.get("features", {})
    for role, key in (("state_key", state_key), ("action_key", action_key)):
        if key not in features:
            vector_keys = [k for k, f in features.items() if f.get("dtype") in ("float32", "float64")]
            flag = "--dataset." + role
            raise DatasetError(f"{root} has no feature {key!r} ({role}). Pass {flag}= one of: {vector_keys}.")
    use_labels = phase_key is not None and phase_key in features
    state_names = channel_names(info, state_key)
    action_names = channel_names(info, action_key)
    grip_source, grip_index = locate_gripper(state_names, action_names, gripper_channel)
    grip = grip_index if grip_source == "state" else None

    columns = ["episode_index", "frame_index", state_key, action_key] + ([phase_key] if use_labels else [])
    table, available = read_frames(root, columns, episodes)
    if table.num_rows == 0:
        raise DatasetError(f"{root} has no frames{' for episodes ' + str(episodes) if episodes else ''}.")
    table = table.sort_by([("episode_index", "ascending"), ("frame_index", "ascending")])
    ep_col = table["episode_index"].to_numpy()
    ep_ids, starts, lengths = np.unique(ep_col, return_index=True, return_counts=True)
    if episodes is not None:
        missing = sorted(set(int(e) for e in episodes) - set(ep_ids.tolist()))
        if missing:
            raise DatasetError(
                f"Episodes {missing[:10]} are not in {root} (it has {len(available)} episodes"
                + (f", indices {min(available)}-{max(available)}" if available else "")
                + "). Pass --dataset.episodes with indices it has."
            )
    if len(ep_ids) < 2:
        raise DatasetError(f"{root} has {len(ep_ids)} episode(s) to rank; curation needs at least two.")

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

    converted: dict[str, np.ndarray] = {}

    def whole(key: str, width: int) -> np.ndarray:
        """Every frame of a column as (frames, width), converted from Arrow once."""
        if key not in converted:
            converted[key] = column_to_numpy(table[key], width)
        return converted[key]

    def take(key: str, width: int, dtype) -> np.ndarray:
        return whole(key, width).astype(dtype, copy=False)[rows]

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
    num = len(ep_ids)
    unsegmented = np.full(num, "", dtype=object)
    events = np.full((num, 2), -1, dtype=np.int64)
    gripper = gripper_full = None
    gripper_name = None
    levels: dict = {}
    if grip_source is not None:
        key = state_key if grip_source == "state" else action_key
        width = len(state_names) if grip_source == "state" else len(action_names)
        column = whole(key, width)[:, grip_index].astype(np.float64)
        gripper = column[rows].astype(np.float32)
        gripper_name = f"{grip_source}:{(state_names if grip_source == 'state' else action_names)[grip_index]}"
        gripper_full = [column[a : a + n].astype(np.float32) for a, n in zip(starts, lengths)]
    if use_labels:
        labels = take(phase_key, 1, np.int64)[..., 0]
        bounds = bounds_from_labels(labels, trunc_lengths)
        full_labels = whole(phase_key, 1).astype(np.int64)[:, 0]
        padded = starts[:, None] + np.minimum(np.arange(int(lengths.max()))[None, :], lengths[:, None] - 1)
        full_bounds = bounds_from_labels(full_labels[padded], lengths)
        events[:, 0] = full_bounds[:, 2, 0]
        source = "labels"
    elif gripper is not None:
        found = segment_gripper(gripper_full)
        full_bounds = found.bounds
        bounds = np.minimum(full_bounds, horizon)
        unsegmented = found.reason.copy()
        # A phase that the truncation cuts away entirely leaves nothing to score.
        events[:, 0], events[:, 1] = found.grasp, found.release
        source = "gripper"
        ok = found.segmented
        levels = {
            "open_high": bool(found.open_high),
            "start_closed": bool(2 * found.start_closed[ok].sum() > ok.sum()) if ok.any() else False,
            "open": float(np.nanmedian(found.open_level[ok])) if ok.any() else float("nan"),
            "hold": float(np.nanmedian(found.hold_level[ok])) if ok.any() else float("nan"),
        }
    else:
        full_bounds = np.zeros((num, NUM_PHASES, 2), dtype=np.int64)
        bounds = full_bounds.copy()
        unsegmented[:] = "no phase labels and no gripper channel"
        source = "none"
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
        meta={
            "total_episodes": int(info.get("total_episodes", len(ep_ids))),
            "truncate": horizon,
            "gripper_levels": levels,
        },
        gripper=gripper,
        gripper_name=gripper_name,
        unsegmented=unsegmented,
        events=events,
        full_bounds=full_bounds,
        gripper_full=gripper_full,
    )
