"""The fast curated-copy writer (`dataset_writer.write_episode_subset`) against LeRobot's
own `delete_episodes`, on real LeRobotDataset folders written here: the same frames,
statistics and metadata; the per-frame `observation.phase` feature; and the clean-up of
staging folders left by killed runs."""

from __future__ import annotations

import dataclasses
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")

from lerobot_phasecure.engine.curation import CurationResult
from lerobot_phasecure.engine.dataset_writer import VideoDatasetError, write_episode_subset
from lerobot_phasecure.engine.export import PHASE_KEY, write_curated_dataset
from lerobot_phasecure.engine.io import STAGING_OWNER_FILE, atomic_directory, clean_stale_staging
from lerobot_phasecure.engine.synthetic import make_episodes, write_dataset

PHASE_FEATURE = {"dtype": "int64", "shape": [1], "names": ["phase"]}


# --- datasets --------------------------------------------------------------------------


def _write_custom(
    root: Path,
    episodes,
    *,
    tasks: list[str],
    with_phase: bool = True,
    data_files_size_in_mb: float | None = None,
    chunks_size: int | None = None,
    video: bool = False,
    video_files_size_in_mb: float | None = None,
) -> Path:
    """A LeRobotDataset written with LeRobot's recorder: one task string per episode,
    optional small data files (several files and chunks) and an optional camera."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {
        "observation.state": {"dtype": "float32", "shape": (len(episodes.state_names),), "names": episodes.state_names},
        "action": {"dtype": "float32", "shape": (len(episodes.action_names),), "names": episodes.action_names},
    }
    if with_phase:
        features[PHASE_KEY] = {"dtype": "int64", "shape": (1,), "names": ["phase"]}
    if video:
        features["observation.images.cam"] = {
            "dtype": "video",
            "shape": (64, 64, 3),
            "names": ["height", "width", "channels"],
        }
    dataset = LeRobotDataset.create(
        "local/custom",
        episodes.fps,
        features,
        root=root,
        use_videos=video,
        data_files_size_in_mb=data_files_size_in_mb,
        video_files_size_in_mb=video_files_size_in_mb,
    )
    if chunks_size:
        dataset.meta.update_chunk_settings(chunks_size=chunks_size)
    rng = np.random.default_rng(0)
    for i, (state, action, phase) in enumerate(zip(episodes.states, episodes.actions, episodes.phases)):
        for t in range(len(state)):
            frame = {"observation.state": state[t], "action": action[t], "task": tasks[i]}
            if with_phase:
                frame[PHASE_KEY] = phase[t : t + 1]
            if video:
                frame["observation.images.cam"] = (rng.random((64, 64, 3)) * 255).astype(np.uint8)
            dataset.add_frame(frame)
        dataset.save_episode()
    dataset.finalize()
    return root


@pytest.fixture(scope="module")
def episodes():
    return make_episodes(10, num_defective=5, seed=11)


@pytest.fixture(scope="module")
def with_phases(tmp_path_factory, episodes) -> Path:
    return write_dataset(episodes, tmp_path_factory.mktemp("wp") / "with_phases")


@pytest.fixture(scope="module")
def without_phases(tmp_path_factory, episodes) -> Path:
    return write_dataset(episodes, tmp_path_factory.mktemp("np") / "without_phases", with_phase_labels=False)


@pytest.fixture(scope="module")
def multi_task_files(tmp_path_factory, episodes) -> Path:
    """Three tasks, one per episode in turn, and data files small enough that the ten
    episodes spread over several files in several chunks (two to four episodes a file)."""
    root = tmp_path_factory.mktemp("mt") / "multi"
    return _write_custom(
        root, episodes, tasks=[f"task {i % 3}" for i in range(10)], data_files_size_in_mb=0.025, chunks_size=2
    )


# --- comparison ------------------------------------------------------------------------


def _data_frame(root: Path) -> pd.DataFrame:
    """All data rows, with the task as text (task indices are the dataset's own)."""
    frame = pq.read_table(root / "data").to_pandas()
    tasks = pd.read_parquet(root / "meta" / "tasks.parquet")
    names = {int(i): t for t, i in zip(tasks.index, tasks["task_index"])}
    frame["task"] = frame["task_index"].map(names)
    return frame.drop(columns="task_index")


def _rel_files(root: Path, sub: str) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in (root / sub).rglob("*") if p.is_file())


def assert_same_dataset(fast: Path, ref: Path, *, stats_rtol: float = 1e-9) -> None:
    """`fast` equals `ref` (a `delete_episodes` output): frames, files, meta/episodes,
    statistics, tasks and info.json (except the storage settings `delete_episodes` resets
    to LeRobot's defaults), and loads with `LeRobotDataset` frame by frame alike."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    assert _rel_files(fast, "data") == _rel_files(ref, "data")
    if (ref / "videos").exists():
        assert _rel_files(fast, "videos") == _rel_files(ref, "videos")
    for rel in _rel_files(ref, "data"):
        assert pq.read_schema(fast / rel).equals(pq.read_schema(ref / rel), check_metadata=True), rel
    pd.testing.assert_frame_equal(_data_frame(fast), _data_frame(ref), check_exact=True)

    ep_fast, ep_ref = pq.read_table(fast / "meta" / "episodes"), pq.read_table(ref / "meta" / "episodes")
    assert ep_fast.schema.equals(ep_ref.schema)
    assert ep_fast.equals(ep_ref)

    s_fast = json.loads((fast / "meta" / "stats.json").read_text())
    s_ref = json.loads((ref / "meta" / "stats.json").read_text())
    assert set(s_fast) == set(s_ref)
    for feature in s_ref:
        assert set(s_fast[feature]) == set(s_ref[feature]), feature
        for stat in s_ref[feature]:
            np.testing.assert_allclose(
                s_fast[feature][stat], s_ref[feature][stat], rtol=stats_rtol, atol=1e-12, err_msg=f"{feature}/{stat}"
            )

    t_fast = pd.read_parquet(fast / "meta" / "tasks.parquet")
    t_ref = pd.read_parquet(ref / "meta" / "tasks.parquet")
    assert sorted(t_fast.index) == sorted(t_ref.index)

    i_fast = json.loads((fast / "meta" / "info.json").read_text())
    i_ref = json.loads((ref / "meta" / "info.json").read_text())
    reset = {"chunks_size", "data_files_size_in_mb", "video_files_size_in_mb"}
    assert {k: v for k, v in i_fast.items() if k not in reset} == {k: v for k, v in i_ref.items() if k not in reset}

    d_fast, d_ref = LeRobotDataset("local/fast", root=fast), LeRobotDataset("local/ref", root=ref)
    assert len(d_fast) == len(d_ref) == i_ref["total_frames"]
    assert d_fast.meta.total_episodes == d_ref.meta.total_episodes
    for i in range(len(d_ref)):
        a, b = d_fast[i], d_ref[i]
        assert a.keys() == b.keys()
        for key in b:
            if key == "task_index":
                continue  # the same task, possibly another index (see test_task_order)
            if hasattr(b[key], "shape"):
                assert (a[key] == b[key]).all(), (i, key)
            else:
                assert a[key] == b[key], (i, key)


def _delete_episodes(source: Path, drop: list[int], out: Path) -> Path:
    from lerobot.datasets.dataset_tools import delete_episodes
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    delete_episodes(LeRobotDataset("local/src", root=source), drop, output_dir=out, repo_id="local/ref")
    return out


def _kept(total: int, drop: list[int]) -> list[int]:
    return [i for i in range(total) if i not in drop]


# --- sameness with delete_episodes -----------------------------------------------------


@pytest.mark.parametrize(
    "name, drop",
    [
        ("with_phases", [1, 4, 5, 9]),
        ("without_phases", [0, 2, 7]),
        ("multi_task_files", [0, 3, 4, 8]),
        ("multi_task_files", [5]),
    ],
)
def test_fast_writer_equals_delete_episodes(request, tmp_path, name, drop):
    source = request.getfixturevalue(name)
    ref = _delete_episodes(source, drop, tmp_path / "ref")
    summary = write_episode_subset(source, _kept(10, drop), tmp_path / "fast", "local/fast")
    assert summary.num_episodes == 10 - len(drop)
    assert_same_dataset(tmp_path / "fast", ref)


def test_several_files_and_chunks_are_mirrored(multi_task_files, tmp_path):
    source_files = _rel_files(multi_task_files, "data")
    assert len(source_files) >= 3 and len({Path(f).parent for f in source_files}) >= 2
    drop = [2, 3, 4]  # a whole file or more, and part of others
    write_episode_subset(multi_task_files, _kept(10, drop), tmp_path / "fast")
    episodes = pq.read_table(tmp_path / "fast" / "meta" / "episodes").to_pandas()
    assert episodes["dataset_from_index"].tolist() == [0, *np.cumsum(episodes["length"])[:-1].tolist()]
    data = pq.read_table(tmp_path / "fast" / "data").to_pandas()
    assert data["index"].tolist() == list(range(len(data)))
    assert sorted(data["episode_index"].unique()) == list(range(7))
    for _, ep in episodes.iterrows():
        rel = f"data/chunk-{ep['data/chunk_index']:03d}/file-{ep['data/file_index']:03d}.parquet"
        rows = pq.read_table(tmp_path / "fast" / rel).to_pandas()
        assert (rows["episode_index"] == ep["episode_index"]).sum() == ep["length"]


def test_task_order_follows_the_source(multi_task_files, tmp_path):
    """delete_episodes numbers the kept tasks in `set` order (it varies between runs);
    the fast writer keeps the source's order. Each frame keeps its task text."""
    write_episode_subset(multi_task_files, [1, 2, 4, 5], tmp_path / "fast")
    tasks = pd.read_parquet(tmp_path / "fast" / "meta" / "tasks.parquet")
    assert list(tasks.index) == ["task 1", "task 2"] and tasks["task_index"].tolist() == [0, 1]
    data = _data_frame(tmp_path / "fast")
    assert data.groupby("episode_index")["task"].first().tolist() == ["task 1", "task 2", "task 1", "task 2"]


def test_the_comparison_can_fail(with_phases, tmp_path):
    ref = _delete_episodes(with_phases, [1, 4], tmp_path / "ref")
    write_episode_subset(with_phases, _kept(10, [1, 5]), tmp_path / "fast")
    with pytest.raises(AssertionError):
        assert_same_dataset(tmp_path / "fast", ref)


# --- videos ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def video_dataset(tmp_path_factory):
    """Six short episodes with a 64x64 camera, one video file per episode."""
    eps = make_episodes(
        6, num_defective=3, seed=4, pregrasp_frames=(8, 10), transport_frames=(8, 10), descend_frames=4, lift_frames=4
    )
    root = tmp_path_factory.mktemp("vid") / "video"
    return _write_custom(root, eps, tasks=["t"] * 6, video=True, video_files_size_in_mb=0.001), eps


def test_whole_video_files_are_copied_like_delete_episodes(video_dataset, tmp_path):
    source, _ = video_dataset
    assert len(_rel_files(source, "videos")) == 6
    ref = _delete_episodes(source, [1, 3], tmp_path / "ref")
    summary = write_episode_subset(source, [0, 2, 4, 5], tmp_path / "fast")
    assert len(summary.video_files) == 4
    assert_same_dataset(tmp_path / "fast", ref)


def test_a_video_file_to_cut_is_refused(tmp_path):
    eps = make_episodes(3, seed=6, pregrasp_frames=(8, 10), transport_frames=(8, 10), descend_frames=4, lift_frames=4)
    source = _write_custom(tmp_path / "one_file", eps, tasks=["t"] * 3, video=True)
    with pytest.raises(VideoDatasetError):
        write_episode_subset(source, [0, 2], tmp_path / "fast")
    assert not (tmp_path / "fast").exists()


# --- the phase feature -----------------------------------------------------------------


def _subset(episodes, kept: list[int], phases: dict[int, np.ndarray]):
    return dataclasses.replace(
        episodes,
        states=[episodes.states[i] for i in kept],
        actions=[episodes.actions[i] for i in kept],
        phases=[phases[i] for i in kept],
        defective=episodes.defective[kept],
        release_fraction=episodes.release_fraction[kept],
    )


def _assert_phase_copy(fast: Path, scratch: Path, phases: dict[int, np.ndarray], kept: list[int]) -> None:
    """`fast` (the fast writer's copy with phases) against `scratch`, the kept episodes
    recorded afresh by LeRobot with those phases: same frames, same per-episode and dataset
    statistics (but those of episode_index and index, which a copy keeps from its source,
    as delete_episodes does)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    info = json.loads((fast / "meta" / "info.json").read_text())
    assert info["features"][PHASE_KEY] == PHASE_FEATURE
    assert list(info["features"]) == list(json.loads((scratch / "meta" / "info.json").read_text())["features"])
    pd.testing.assert_frame_equal(_data_frame(fast), _data_frame(scratch), check_exact=True)
    for rel in _rel_files(fast, "data"):
        assert pq.read_schema(fast / rel).field(PHASE_KEY).type == pq.read_schema(scratch / rel).field(PHASE_KEY).type

    own = ("stats/episode_index/", "stats/index/")
    ep_fast = pq.read_table(fast / "meta" / "episodes").to_pandas()
    ep_scratch = pq.read_table(scratch / "meta" / "episodes").to_pandas()
    assert [c for c in ep_fast.columns if not c.startswith(own)] == [
        c for c in ep_scratch.columns if not c.startswith(own)
    ]
    for column in ep_scratch.columns:
        if column.startswith(own):
            continue
        for a, b in zip(ep_fast[column], ep_scratch[column]):
            np.testing.assert_allclose(
                np.asarray(a, dtype=float) if column != "tasks" else 0,
                np.asarray(b, dtype=float) if column != "tasks" else 0,
                rtol=1e-12,
                err_msg=column,
            )
    assert (
        pq.read_schema(fast / "meta/episodes/chunk-000/file-000.parquet").field(f"stats/{PHASE_KEY}/min").type
        == pq.read_schema(scratch / "meta/episodes/chunk-000/file-000.parquet").field(f"stats/{PHASE_KEY}/min").type
    )

    s_fast = json.loads((fast / "meta" / "stats.json").read_text())
    s_scratch = json.loads((scratch / "meta" / "stats.json").read_text())
    assert set(s_fast) == set(s_scratch)
    for feature in ("observation.state", "action", PHASE_KEY, "timestamp", "frame_index", "task_index"):
        for stat in s_scratch[feature]:
            # The recorder aggregates episode by episode, the copy all at once: rounding differs.
            np.testing.assert_allclose(
                s_fast[feature][stat], s_scratch[feature][stat], rtol=1e-7, atol=1e-12, err_msg=f"{feature}/{stat}"
            )

    dataset = LeRobotDataset("local/fast", root=fast)
    assert dataset.meta.features[PHASE_KEY]["shape"] == (1,)
    expected = np.concatenate([phases[e] for e in kept])
    got = np.array([int(dataset[i][PHASE_KEY]) for i in range(len(dataset))])
    np.testing.assert_array_equal(got, expected)


def test_phase_feature_is_added(without_phases, episodes, tmp_path):
    kept = [0, 2, 3, 6, 8, 9]
    rng = np.random.default_rng(1)
    phases = {e: rng.integers(0, 4, len(episodes.states[e])).astype(np.int64) for e in kept}
    write_episode_subset(
        without_phases, kept, tmp_path / "fast", extra_features={PHASE_KEY: (phases, dict(PHASE_FEATURE))}
    )
    scratch = write_dataset(_subset(episodes, kept, phases), tmp_path / "scratch", ground_truth=False)
    _assert_phase_copy(tmp_path / "fast", scratch, phases, kept)


def test_phase_feature_replaces_the_sources(with_phases, episodes, tmp_path):
    kept = [1, 2, 5, 7]
    phases = {e: (3 - episodes.phases[e]).astype(np.int64) for e in kept}  # differs from the recorded
    assert all((phases[e] != episodes.phases[e]).any() for e in kept)
    write_episode_subset(
        with_phases, kept, tmp_path / "fast", extra_features={PHASE_KEY: (phases, dict(PHASE_FEATURE))}
    )
    scratch = write_dataset(_subset(episodes, kept, phases), tmp_path / "scratch", ground_truth=False)
    _assert_phase_copy(tmp_path / "fast", scratch, phases, kept)


def test_phase_feature_in_several_files(multi_task_files, episodes, tmp_path):
    kept = [0, 1, 4, 5, 6, 9]
    phases = {e: np.roll(episodes.phases[e], 3).astype(np.int64) for e in kept}
    write_episode_subset(
        multi_task_files, kept, tmp_path / "fast", extra_features={PHASE_KEY: (phases, dict(PHASE_FEATURE))}
    )
    data = pq.read_table(tmp_path / "fast" / "data").to_pandas()
    for new, old in enumerate(kept):
        rows = data[data["episode_index"] == new].sort_values("frame_index")
        np.testing.assert_array_equal(rows[PHASE_KEY].to_numpy(), phases[old])


def test_phase_labels_are_checked(without_phases, episodes, tmp_path):
    kept = [0, 1]
    good = {e: episodes.phases[e].astype(np.int64) for e in kept}
    with pytest.raises(ValueError, match="episode 1"):
        write_episode_subset(
            without_phases,
            kept,
            tmp_path / "a",
            extra_features={PHASE_KEY: ({**good, 1: good[1][:-1]}, dict(PHASE_FEATURE))},
        )
    with pytest.raises(ValueError, match="kept episode 1"):
        write_episode_subset(
            without_phases, kept, tmp_path / "b", extra_features={PHASE_KEY: ({0: good[0]}, dict(PHASE_FEATURE))}
        )


# --- write_curated_dataset -------------------------------------------------------------


def _result(kept: list[int], total: int) -> CurationResult:
    scores = pd.DataFrame(
        {
            "episode_index": range(total),
            "aggregate": np.linspace(0, 1, total),
            "kept": [i in kept for i in range(total)],
        }
    )
    return CurationResult(kept, _kept(total, kept), scores, {"num_episodes": total, "strategy": "test"})


def test_write_curated_dataset_with_phase_labels(without_phases, episodes, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    kept = [1, 3, 4, 8]
    phases = {e: episodes.phases[e] for e in range(10)}
    out = write_curated_dataset(without_phases, _result(kept, 10), tmp_path / "curated", phase_labels=phases)
    dataset = LeRobotDataset("local/curated", root=out)
    assert dataset.meta.total_episodes == 4 and PHASE_KEY in dataset.meta.features
    np.testing.assert_array_equal(
        [int(dataset[i][PHASE_KEY]) for i in range(len(dataset))], np.concatenate([phases[e] for e in kept])
    )
    settings = json.loads((out / "phasecure" / "curation.json").read_text())
    assert settings["kept_episodes"] == kept and settings["phase_feature"] == PHASE_KEY
    with pytest.raises(Exception, match="outside 0..3"):
        write_curated_dataset(
            without_phases, _result(kept, 10), tmp_path / "bad", phase_labels={e: p + 4 for e, p in phases.items()}
        )


def test_write_curated_dataset_equals_delete_episodes(multi_task_files, tmp_path):
    kept = [0, 2, 3, 5, 9]
    out = write_curated_dataset(multi_task_files, _result(kept, 10), tmp_path / "curated")
    ref = _delete_episodes(multi_task_files, _kept(10, kept), tmp_path / "ref")
    assert_same_dataset(out, ref)


def test_write_curated_dataset_cuts_videos_with_delete_episodes(tmp_path):
    """A video file holding kept and dropped episodes: LeRobot re-encodes it, and the phase
    feature is added to that copy."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    eps = make_episodes(4, seed=8, pregrasp_frames=(8, 10), transport_frames=(8, 10), descend_frames=4, lift_frames=4)
    source = _write_custom(tmp_path / "one_file", eps, tasks=["t"] * 4, video=True, with_phase=False)
    assert len(_rel_files(source, "videos")) == 1
    kept = [0, 2, 3]
    phases = {e: eps.phases[e] for e in kept}
    out = write_curated_dataset(source, _result(kept, 4), tmp_path / "curated", phase_labels=phases)
    dataset = LeRobotDataset("local/curated", root=out)
    assert dataset.meta.total_episodes == 3
    np.testing.assert_array_equal(
        [int(dataset[i][PHASE_KEY]) for i in range(len(dataset))], np.concatenate([phases[e] for e in kept])
    )
    assert dataset[len(dataset) - 1]["observation.images.cam"].shape == (3, 64, 64)
    assert not list(tmp_path.glob(".curated.tmp-*"))


# --- staging folders of killed runs ----------------------------------------------------


def _staging(parent: Path, name: str, owner: dict | None) -> Path:
    folder = parent / f".curated.tmp-{name}"
    (folder / "out" / "data").mkdir(parents=True)
    (folder / "out" / "data" / "file.parquet").write_bytes(b"x" * 100)
    if owner is not None:
        (folder / STAGING_OWNER_FILE).write_text(json.dumps(owner))
    return folder


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_stale_staging_of_a_dead_run_is_removed_and_a_live_one_kept(tmp_path):
    from lerobot_phasecure.engine.io import _owner_record

    host = socket.gethostname()
    dead = _staging(tmp_path, "dead", {"pid": _dead_pid(), "hostname": host})
    live = _staging(tmp_path, "live", _owner_record())
    reused = _staging(tmp_path, "reused", {**_owner_record(), "start_time": "1"})  # our pid, another process's
    foreign = _staging(tmp_path, "foreign", {"pid": _dead_pid(), "hostname": host + "-elsewhere"})
    unknown = _staging(tmp_path, "unknown", None)
    other = tmp_path / ".curated_other.tmp-dead"
    other.mkdir()
    (other / STAGING_OWNER_FILE).write_text(json.dumps({"pid": _dead_pid(), "hostname": host}))

    with atomic_directory(tmp_path / "curated") as staging:
        staging.mkdir()
        (staging / "done").write_text("1")
        mine = staging.parent
        assert json.loads((mine / STAGING_OWNER_FILE).read_text())["pid"] == os.getpid()
        removed, reported = clean_stale_staging(tmp_path / "curated")  # a second run meanwhile
        assert mine.exists() and removed == [] and mine not in reported
    assert (tmp_path / "curated" / "done").is_file()
    assert not dead.exists() and not reused.exists()
    assert live.exists() and foreign.exists() and unknown.exists() and other.exists()
    assert not mine.exists()


def test_clean_stale_staging_reports(tmp_path):
    dead = _staging(tmp_path, "dead", {"pid": _dead_pid(), "hostname": socket.gethostname()})
    unknown = _staging(tmp_path, "unknown", None)
    removed, reported = clean_stale_staging(tmp_path / "curated")
    assert removed == [dead] and reported == [unknown]


def test_a_killed_curate_leaves_a_staging_folder_the_next_run_removes(without_phases, tmp_path):
    """A real run killed in the middle of writing, then a second run."""
    code = f"""
import os, signal
from pathlib import Path
import lerobot_phasecure.engine.dataset_writer as w
from lerobot_phasecure.engine.export import write_curated_dataset
from lerobot_phasecure.engine.curation import CurationResult
import pandas as pd
real = w.write_episode_subset
def killed(*a, **k):
    real(*a, **k)
    os.kill(os.getpid(), signal.SIGKILL)
w.write_episode_subset = killed
scores = pd.DataFrame({{"episode_index": range(10)}})
write_curated_dataset({str(without_phases)!r}, CurationResult([0, 1, 2], list(range(3, 10)), scores, {{}}),
                      {str(tmp_path / "curated")!r})
"""
    proc = subprocess.run([sys.executable, "-c", code], env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert proc.returncode == -9
    left = list(tmp_path.glob(".curated.tmp-*"))
    assert len(left) == 1 and (left[0] / "out" / "meta" / "info.json").is_file()
    assert not (tmp_path / "curated").exists()
    write_curated_dataset(without_phases, _result([0, 1, 2], 10), tmp_path / "curated")
    assert not list(tmp_path.glob(".curated.tmp-*"))
    assert (tmp_path / "curated" / "meta" / "info.json").is_file()


# --- LeRobot's statistics functions, loaded without torch --------------------------------


def test_stats_functions_from_lerobots_source_equal_the_module(tmp_path):
    """The functions the writer compiles from LeRobot's compute_stats.py give what the
    imported module gives; and a fresh process that writes a copy never imports torch."""
    from lerobot.datasets import compute_stats

    from lerobot_phasecure.engine.dataset_writer import _load_stats_from_source

    loaded = _load_stats_from_source(Path(compute_stats.__file__))
    rng = np.random.default_rng(3)
    features = {"s": {"dtype": "float32", "shape": (3,)}, "p": {"dtype": "int64", "shape": (1,)}}
    episodes = [
        {"s": rng.normal(size=(n, 3)).astype(np.float32), "p": rng.integers(0, 4, (n, 1))} for n in (40, 75, 120)
    ]
    ours = [loaded["compute_episode_stats"](e, features) for e in episodes]
    theirs = [compute_stats.compute_episode_stats(e, features) for e in episodes]
    for a, b in zip([*ours, loaded["aggregate_stats"](ours)], [*theirs, compute_stats.aggregate_stats(theirs)]):
        assert a.keys() == b.keys()
        for feature in b:
            assert a[feature].keys() == b[feature].keys()
            for stat in b[feature]:
                np.testing.assert_array_equal(a[feature][stat], b[feature][stat])


def test_a_copy_does_not_import_torch(without_phases, tmp_path):
    """(And the phase statistics it computes there are LeRobot's: compared in-process.)"""
    code = f"""
import sys
import numpy as np
import pyarrow.parquet as pq
from lerobot_phasecure.engine.dataset_writer import lerobot_stats_functions, write_episode_subset
lengths = pq.read_table({str(without_phases / "meta" / "episodes")!r}).column("length").to_numpy()
phases = {{e: np.arange(lengths[e]) * 4 // lengths[e] for e in (0, 3, 4)}}
write_episode_subset({str(without_phases)!r}, [0, 3, 4], {str(tmp_path / "out")!r},
                     extra_features={{"observation.phase": (phases, {PHASE_FEATURE!r})}})
assert lerobot_stats_functions().origin.endswith("compute_stats.py"), lerobot_stats_functions().origin
print("torch" in sys.modules, any(m.startswith("lerobot.datasets") for m in sys.modules))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]
    lengths = pq.read_table(without_phases / "meta" / "episodes").column("length").to_numpy()
    phases = {e: np.arange(lengths[e]) * 4 // lengths[e] for e in (0, 3, 4)}
    write_episode_subset(
        without_phases, [0, 3, 4], tmp_path / "in_process", extra_features={PHASE_KEY: (phases, dict(PHASE_FEATURE))}
    )
    for part in ("meta/stats.json", "meta/info.json"):
        assert (tmp_path / "out" / part).read_text() == (tmp_path / "in_process" / part).read_text()
    assert pq.read_table(tmp_path / "out" / "meta" / "episodes").equals(
        pq.read_table(tmp_path / "in_process" / "meta" / "episodes")
    )
