"""`phasecure generate` in real LIBERO: schema, ground truth, reproducibility, resumption,
and the curation engine reading the result."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from lerobot_phasecure.engine.diagnostics import GROUND_TRUTH_FILE
from lerobot_phasecure.testbed.generate import GenerateConfig, generate
from lerobot_phasecure.testbed.seeds import DEMO_SEED_RANGE

pytestmark = [pytest.mark.libero, pytest.mark.slow]
TASK = "libero_goal_8"
SMALL = dict(tasks=[TASK], num_episodes=4, num_defective=2, num_workers=1, progress=False)


def _columns(root):
    files = sorted((root / "data").rglob("*.parquet"))
    table = pq.read_table(files[0]) if len(files) == 1 else None
    assert table is not None, files
    return {
        k: np.asarray(table.column(k).to_pylist())
        for k in ("observation.state", "observation.phase", "action", "episode_index")
    }


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen")
    (root,) = generate(GenerateConfig(output_dir=str(out), keep_work=True, **SMALL))
    return out, root


def test_dataset_schema(generated):
    _, root = generated
    info = json.loads((root / "meta" / "info.json").read_text())
    feats = info["features"]
    assert info["fps"] == 20 and info["total_episodes"] == 4
    state_names = feats["observation.state"]["names"]
    assert (
        feats["observation.state"]["dtype"] == "float32" and len(state_names) == feats["observation.state"]["shape"][0]
    )
    assert sum("gripper" in n for n in state_names) == 1
    assert feats["observation.phase"]["dtype"] == "int64" and list(feats["observation.phase"]["shape"]) == [1]
    assert feats["action"]["names"] == ["delta_x", "delta_y", "delta_z", "gripper"]
    cols = _columns(root)
    for e in range(4):
        phases = cols["observation.phase"][cols["episode_index"] == e].reshape(-1)
        assert set(phases.tolist()) == {0, 1, 2, 3} and np.all(np.diff(phases) >= 0)
    tasks = root / "meta" / "tasks.parquet"
    assert "bowl" in str(
        pq.read_table(tasks).to_pandas().index.tolist() + pq.read_table(tasks).to_pandas().columns.tolist()
    )


def test_ground_truth_sidecar(generated):
    _, root = generated
    truth = json.loads((root / GROUND_TRUTH_FILE).read_text())
    eps = truth["episodes"]
    assert [e["episode_index"] for e in eps] == [0, 1, 2, 3]
    assert sum(e["defective"] for e in eps) == 2
    for e in eps:
        assert DEMO_SEED_RANGE[0] <= e["seed"] < DEMO_SEED_RANGE[1]
        if e["defective"]:
            assert e["defect"] == "early_release" and 0.3 <= e["release_fraction"] <= 0.7
        else:
            assert e["defect"] is None and e["release_fraction"] is None


def test_resume_regenerates_only_missing_episodes_and_is_reproducible(generated):
    out, root = generated
    work = out / ".work" / TASK
    files = sorted(work.glob("episode_*.npz"))
    assert len(files) == 4
    before = _columns(root)
    kept_mtime = {f: f.stat().st_mtime_ns for f in files[1:]}
    files[0].unlink()  # as if the run had been killed before this episode finished
    (root2,) = generate(GenerateConfig(output_dir=str(out), overwrite=True, keep_work=True, **SMALL))
    assert {f: f.stat().st_mtime_ns for f in files[1:]} == kept_mtime
    after = _columns(root2)
    for key in before:
        np.testing.assert_array_equal(before[key], after[key])
    assert not [p for p in out.iterdir() if ".tmp" in p.name]


def test_changed_settings_do_not_mix_with_old_episodes(generated):
    out, _ = generated
    with pytest.raises(ValueError, match="other settings"):
        generate(GenerateConfig(output_dir=str(out), overwrite=True, keep_work=True, **{**SMALL, "seed": 5}))


def test_uniform_gripper_timing_keeps_the_clean_episodes(generated):
    from lerobot_phasecure import curate

    _, root = generated
    truth = json.loads((root / GROUND_TRUTH_FILE).read_text())
    clean = {e["episode_index"] for e in truth["episodes"] if not e["defective"]}
    result = curate(root, strategy="uniform", metric="gripper_timing", keep_fraction=0.5)
    assert set(int(e) for e in result.kept_episodes) == clean
