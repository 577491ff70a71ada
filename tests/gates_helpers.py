"""The expert's gates for one task, shared by the `test_testbed_gates_<task>.py` files (no tests of its own) (one
file per task keeps each file's run time near a minute).

Gates, on the dataset's own demo seeds: clean demonstrations succeed at least 95% of the
time; defective ones drop the object and fail; phases are sequential and non-empty, DESCEND
and LIFT have their fixed lengths, and the online tracker reproduces the recorded labels.
"""

import multiprocessing as mp

from lerobot_phasecure.engine.phases import Phase
from lerobot_phasecure.testbed.config import load_task
from lerobot_phasecure.testbed.generate import check_demo

NUM_CLEAN, NUM_DEFECTIVE = 20, 4


def run_batch(task: str) -> list[tuple[bool, dict]]:
    """(defective, check_demo outcome) for NUM_CLEAN clean and NUM_DEFECTIVE defective demos."""
    jobs = [(task, i, False) for i in range(NUM_CLEAN)] + [(task, 1000 + i, True) for i in range(NUM_DEFECTIVE)]
    with mp.get_context("spawn").Pool(2) as pool:
        results = pool.starmap(check_demo, jobs, chunksize=3)
    return [(job[2], out) for job, out in zip(jobs, results)]


def clean_success_rate(outcomes) -> float:
    clean = [o for d, o in outcomes if not d]
    assert len(clean) == NUM_CLEAN
    return sum(o["success_at_end"] and o["finished"] for o in clean) / len(clean)


def check_defective_fail(outcomes) -> None:
    bad = [o for d, o in outcomes if d]
    assert len(bad) == NUM_DEFECTIVE
    assert not any(o["success"] for o in bad), [o["ground_truth"] for o in bad if o["success"]]
    assert all(0.3 <= o["ground_truth"]["release_fraction"] <= 0.7 for o in bad)


def check_phases(task: str, outcomes) -> None:
    cfg = load_task(task)
    for _, o in outcomes:
        lengths = o["phase_lengths"]
        assert o["sequential"] and all(n > 0 for n in lengths), lengths
        assert lengths[Phase.DESCEND] == cfg.descend_steps and lengths[Phase.LIFT] == cfg.lift_steps, lengths
        assert o["tracker_agrees"]
