"""In-process trainer of the `phase_mlp` policy, for the experiments.

`lerobot-train --policy.type=phase_mlp` trains the same model through LeRobot's generic
loop (a DataLoader over `LeRobotDataset` items). The experiments train hundreds of
policies, so this trainer loads the kept episodes' frames once into tensors, normalises
them once with the policy's own preprocessor, assembles the policy's input once, and runs
the policy's own loss (`PhaseMLPPolicy.loss`, which `forward` calls) with the optimiser of
the policy's `get_optimizer_preset()` and lerobot-train's gradient clip.
Normalisation statistics come from the episodes trained on, not from the whole dataset.
It writes a LeRobot checkpoint folder that `PhaseMLPPolicy.from_pretrained`,
`make_pre_post_processors(..., pretrained_path=...)` and `lerobot-eval --policy.path` load.

    path = train_policy("data/libero_object_0", episodes=kept, seed=42, output_dir="runs/x")
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np
import torch
from lerobot.configs import FeatureType
from lerobot.utils.constants import ACTION
from lerobot.utils.feature_utils import dataset_to_policy_features

from lerobot_phasecure.engine.episodes import column_to_numpy, read_frames
from lerobot_phasecure.engine.phases import PHASE_NAMES
from lerobot_phasecure.policies.phase_mlp.configuration_phase_mlp import PhaseMLPConfig

logger = logging.getLogger(__name__)

PRETRAINED_DIRNAME = "pretrained_model"
SUMMARY_FILENAME = "phasecure_training.json"
# Statistics LeRobot's normaliser may ask for, whichever normalisation mode is configured.
_QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}


class TrainingDataError(ValueError):
    """The dataset cannot train a phase_mlp policy (missing feature, bad episode, bad phase label)."""


def _read_info(dataset_root: Path) -> dict:
    info_path = dataset_root / "meta" / "info.json"
    if not info_path.is_file():
        raise TrainingDataError(f"{dataset_root} is not a LeRobotDataset: {info_path} does not exist.")
    return json.loads(info_path.read_text())


def load_frames(
    dataset_root: str | Path, keys: Sequence[str], episodes: Sequence[int] | None = None
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Read the frames of `episodes` (all when None) straight from the dataset's parquet files.

    No video is decoded and no `LeRobotDataset` is built. Frames are returned in the order
    of the dataset's global `index`.

    Args:
        dataset_root: root folder of a LeRobotDataset (v3 layout: meta/info.json, data/*/*.parquet).
        keys: the feature columns to read.
        episodes: episode indices to keep; None keeps every episode.

    Returns:
        ({key: (N, D) array}, episode_index (N,)).

    Raises:
        TrainingDataError: a requested key or episode is not in the dataset.
    """
    root = Path(dataset_root)
    info = _read_info(root)
    missing = [key for key in keys if key not in info["features"]]
    if missing:
        raise TrainingDataError(
            f"Dataset {root} lacks the feature(s) {missing} the policy needs; it has {sorted(info['features'])}."
        )
    if not sorted((root / "data").glob("**/*.parquet")):
        raise TrainingDataError(f"Dataset {root} has no data files under {root / 'data'}.")
    columns = [*dict.fromkeys([*keys, "episode_index", "index"])]
    if episodes is not None and len(list(episodes)) == 0:
        raise TrainingDataError("The episode list is empty: nothing to train on.")
    table, available = read_frames(root, columns, episodes)
    if episodes is not None:
        wanted = np.unique(np.asarray(list(episodes), dtype=np.int64))
        present = np.asarray(sorted(available), dtype=np.int64)
        absent = np.setdiff1d(wanted, present)
        if absent.size:
            raise TrainingDataError(
                f"Episode(s) {absent.tolist()[:10]} are not in dataset {root} (it has episodes "
                f"{int(present.min())}..{int(present.max())}, {present.size} in all)."
            )
    table = table.sort_by("index")
    # Copies, so that the arrays are writable and torch can share them.
    frames = {key: column_to_numpy(table.column(key)).copy() for key in keys}
    return frames, table.column("episode_index").to_numpy()


def compute_stats(frames: dict[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
    """Per-feature statistics in LeRobot's `meta/stats.json` form (mean, std, min, max, count, quantiles)."""
    stats = {}
    for key, values in frames.items():
        x = values.astype(np.float64)
        stats[key] = {
            "mean": x.mean(axis=0),
            "std": x.std(axis=0),
            "min": x.min(axis=0),
            "max": x.max(axis=0),
            "count": np.array([x.shape[0]]),
            **{name: np.quantile(x, q, axis=0) for name, q in _QUANTILES.items()},
        }
    return stats


def _policy_config(info: dict, device: str, policy_overrides: dict | None):
    features = dataset_to_policy_features(info["features"])
    outputs = {k: ft for k, ft in features.items() if ft.type is FeatureType.ACTION}
    inputs = {k: ft for k, ft in features.items() if k not in outputs}
    config = PhaseMLPConfig(device=device, push_to_hub=False, **(policy_overrides or {}))
    config.input_features, config.output_features = inputs, outputs
    try:
        config.validate_features()
    except ValueError as e:
        raise TrainingDataError(str(e)) from e
    return config


def _check_phases(phase: np.ndarray, episode_index: np.ndarray, num_phases: int, key: str) -> None:
    bad = (phase < 0) | (phase >= num_phases) | (phase != np.round(phase))
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise TrainingDataError(
            f"Episode {int(episode_index[row])} has phase label {phase[row].item()} in {key!r}, outside "
            f"0..{num_phases - 1} ({', '.join(PHASE_NAMES[:num_phases])})."
        )


def train_policy(
    dataset_root: str | Path,
    episodes: Sequence[int] | None = None,
    *,
    seed: int,
    output_dir: str | Path,
    epochs: int = 300,
    batch_size: int = 256,
    num_threads: int | None = 1,
    policy_overrides: dict | None = None,
) -> Path:
    """Train a `phase_mlp` policy on the kept episodes of a dataset and save a LeRobot checkpoint.

    Args:
        dataset_root: root of a LeRobotDataset with `observation.phase`, the state features
            and `action`.
        episodes: indices of the episodes to train on (a curation's kept list); None means all.
        seed: seeds the initial weights and the shuffling. Same seed, data and thread count
            give the same weights on CPU.
        output_dir: folder to write; the checkpoint goes to `output_dir/pretrained_model`.
        epochs: passes over the kept frames (the paper: 300).
        batch_size: frames per optimiser step; the last batch of an epoch may be smaller,
            as in lerobot-train (`drop_last=False`).
        num_threads: torch CPU threads for the duration of training (None: leave as is).
            Default 1: this small MLP gains little from a second thread, and on a shared
            machine a second thread contends with the other jobs for every step.
        policy_overrides: PhaseMLPConfig fields to change (e.g. {"hidden_dims": [128, 128]}).

    Returns:
        The checkpoint folder (`output_dir/pretrained_model`).

    Raises:
        TrainingDataError: the dataset lacks a needed feature, an episode is not in it, or a
            phase label lies outside the phases.
    """
    # The model and its processors import LeRobot's policy stack (about 3 s more than this
    # module's imports), which `phasecure train --help` must not pay for.
    from lerobot_phasecure.policies.phase_mlp.modeling_phase_mlp import PhaseMLPPolicy
    from lerobot_phasecure.policies.phase_mlp.processor_phase_mlp import make_phase_mlp_pre_post_processors

    if epochs < 1 or batch_size < 1:
        raise ValueError(f"epochs and batch_size must be positive; got epochs={epochs}, batch_size={batch_size}.")
    started = time.perf_counter()
    previous_threads = torch.get_num_threads()
    if num_threads is not None:
        torch.set_num_threads(num_threads)
    # As the fit converges, Adam's state and the gradients fall into float32's subnormal
    # range, where CPU arithmetic is many times slower (results/REPORT.md, training speed).
    # Flushing subnormals to zero keeps every step at the first epoch's cost; values below
    # 1e-38 do not change the fit.
    flush_supported = torch.set_flush_denormal(True)
    try:
        root = Path(dataset_root)
        info = _read_info(root)
        config = _policy_config(info, "cpu", policy_overrides)
        keys = [*config.state_feature_keys, config.phase_key, ACTION]
        frames, episode_index = load_frames(root, keys, episodes)
        _check_phases(frames[config.phase_key], episode_index, config.num_phases, config.phase_key)
        stats = compute_stats({k: v for k, v in frames.items() if k != config.phase_key})
        loaded_s = time.perf_counter() - started

        torch.manual_seed(seed)
        policy = PhaseMLPPolicy(config)
        policy.train()
        preprocessor, postprocessor = make_phase_mlp_pre_post_processors(config, dataset_stats=stats)
        tensors = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in frames.items() if k != config.phase_key}
        tensors[config.phase_key] = torch.as_tensor(frames[config.phase_key], dtype=torch.int64)
        # The policy's own preprocessor normalises every frame once, exactly as lerobot-train
        # does per batch, and the policy assembles every frame's input (state, phase one-hot)
        # once; each step then runs the policy's loss on a batch of rows.
        data = preprocessor(tensors)
        inputs, targets = policy.model_input(data), data[ACTION]

        optimizer_cfg = config.get_optimizer_preset()
        optimizer = optimizer_cfg.build(policy.get_optim_params())
        params = [p for p in policy.parameters() if p.requires_grad]
        generator = torch.Generator().manual_seed(seed)
        num_frames = len(episode_index)
        epoch_losses, epoch_seconds = [], []
        steps = 0
        for _ in range(epochs):
            epoch_start = time.perf_counter()
            order = torch.randperm(num_frames, generator=generator)
            total = 0.0
            for start in range(0, num_frames, batch_size):
                rows = order[start : start + batch_size]
                loss, _ = policy.loss(inputs[rows], targets[rows])
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(params, optimizer_cfg.grad_clip_norm)
                optimizer.step()
                total += float(loss.detach()) * len(rows)
                steps += 1
            epoch_losses.append(total / num_frames)
            epoch_seconds.append(time.perf_counter() - epoch_start)
        policy.eval()
        trained_s = time.perf_counter() - started - loaded_s

        out = Path(output_dir) / PRETRAINED_DIRNAME
        policy.save_pretrained(out)
        preprocessor.save_pretrained(out)
        postprocessor.save_pretrained(out)
        kept = np.unique(episode_index).tolist()
        summary = {
            "dataset_root": str(root),
            "episodes": kept,
            "num_episodes": len(kept),
            "num_frames": int(num_frames),
            "seed": seed,
            "epochs": epochs,
            "batch_size": batch_size,
            "optimizer_steps": steps,
            "num_threads": torch.get_num_threads(),
            "final_loss": epoch_losses[-1],
            "epoch_losses": epoch_losses,
            "epoch_seconds": epoch_seconds,
            "load_s": loaded_s,
            "train_s": trained_s,
            "stats_from": "the kept episodes",
        }
        (Path(output_dir) / SUMMARY_FILENAME).write_text(json.dumps(summary, indent=2))
        logger.info(
            "trained phase_mlp on %d episodes (%d frames), %d steps in %.1f s, final loss %.4g -> %s",
            len(kept),
            num_frames,
            steps,
            trained_s,
            epoch_losses[-1],
            out,
        )
        return out
    finally:
        torch.set_num_threads(previous_threads)
        if flush_supported:
            torch.set_flush_denormal(False)


def _read_episode_list(path: Path) -> list[int]:
    """Episode indices from a JSON file: a list of ints, or an object with a "kept_episodes"/"episodes" list."""
    data = json.loads(Path(path).read_text())
    if isinstance(data, dict):
        for key in ("kept_episodes", "episodes", "kept"):
            if key in data:
                data = data[key]
                break
        else:
            raise ValueError(f"{path} has no 'kept_episodes' or 'episodes' list.")
    if not isinstance(data, list) or not all(isinstance(e, int) for e in data):
        raise ValueError(f"{path} must hold a list of episode indices.")
    return data


@dataclass
class TrainConfig:
    """Train the phase-conditioned MLP policy on a LeRobotDataset and save a LeRobot checkpoint."""

    # Root folder of the LeRobotDataset to train on.
    dataset_root: Path | None = None
    # Folder to write; the checkpoint goes to OUTPUT_DIR/pretrained_model.
    output_dir: Path = Path("outputs/train/phase_mlp")
    # Episode indices to train on (e.g. '[0,3,7]'); default every episode.
    episodes: list[int] | None = None
    # JSON file with the episodes to train on: a list, or an object with a 'kept_episodes' list.
    episodes_file: Path | None = None
    # Seed of the initial weights and of the shuffling.
    seed: int = 42
    # Passes over the kept frames.
    epochs: int = 300
    # Frames per optimiser step.
    batch_size: int = 256
    # Torch CPU threads while training (1 is fastest on a busy machine; see train_policy).
    num_threads: int = 1
    # Hidden-layer widths of the MLP.
    hidden_dims: list[int] = field(default_factory=lambda: [256, 256])


def main(cfg: TrainConfig | None = None) -> int:
    """`phasecure train`: parse the options, train, print the checkpoint path."""
    if cfg is None:
        cfg = draccus.parse(TrainConfig)
    if cfg.dataset_root is None:
        raise SystemExit("phasecure train: --dataset_root is required.")
    if cfg.episodes is not None and cfg.episodes_file is not None:
        raise SystemExit("phasecure train: give --episodes or --episodes_file, not both.")
    episodes = _read_episode_list(cfg.episodes_file) if cfg.episodes_file is not None else cfg.episodes
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    path = train_policy(
        cfg.dataset_root,
        episodes,
        seed=cfg.seed,
        output_dir=cfg.output_dir,
        epochs=cfg.epochs,
        batch_size=cfg.batch_size,
        num_threads=cfg.num_threads,
        policy_overrides={"hidden_dims": list(cfg.hidden_dims)},
    )
    print(path)
    return 0


__all__ = ["TrainConfig", "TrainingDataError", "compute_stats", "load_frames", "main", "train_policy"]
