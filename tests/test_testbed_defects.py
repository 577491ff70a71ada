"""The defect classes beside early release, in real LIBERO: a missed grasp in DESCEND, a
tremor in TRANSPORT and a distributed defect (drift plus a hesitant grasp). The clean
expert's success is gated in test_testbed_gates.py; here each defect's own behaviour."""

import multiprocessing as mp

import numpy as np
import pytest

from lerobot_phasecure.engine.metrics.smoothness import sparc
from lerobot_phasecure.engine.phases import Phase
from lerobot_phasecure.testbed.config import load_task
from lerobot_phasecure.testbed.defects import make_defect
from lerobot_phasecure.testbed.generate import check_demo, simulate_demo

TASKS = ["libero_object_0", "libero_spatial_0", "libero_goal_8"]
PER_TASK = 3


def _demos(jobs: list[tuple]) -> list[dict]:
    with mp.get_context("spawn").Pool(2) as pool:
        return pool.starmap(check_demo, jobs)


@pytest.fixture(scope="module")
def failing_demos():
    """Three demonstrations per task of each defect that must fail."""
    jobs = [(t, 1000 + i, True, d) for d in ("missed_grasp", "drift_hesitant") for t in TASKS for i in range(PER_TASK)]
    return {(job[3], job[0], job[1]): out for job, out in zip(jobs, _demos(jobs))}


def _outcomes(demos, defect):
    return [o for (d, _, _), o in demos.items() if d == defect]


pytestmark = [pytest.mark.libero, pytest.mark.slow]


def test_missed_grasp_closes_in_descend_on_air_and_fails(failing_demos):
    for o in _outcomes(failing_demos, "missed_grasp"):
        assert not o["success"], o["ground_truth"]
        assert o["object_lift"] < 0.03, f"the object was carried ({o['object_lift']:.3f} m)"
        first_close = int(np.argmax(o["action"][:, 3] > 0))
        assert o["phase"][first_close] == Phase.DESCEND
        assert first_close - int(np.argmax(o["phase"] == Phase.DESCEND)) == o["ground_truth"]["close_step"]


def test_drift_with_hesitant_grasp_fails(failing_demos):
    for o in _outcomes(failing_demos, "drift_hesitant"):
        assert not o["success"], o["ground_truth"]
        lift = o["action"][o["phase"] == Phase.LIFT]
        hesitation = o["ground_truth"]["hesitation"]
        assert (lift[:hesitation, 3] < 1).all() and (lift[hesitation:, 3] == 1).all()


def test_the_distributed_defects_parts_alone_mostly_succeed():
    """No single phase carries the signal: with the drift or the hesitation switched off,
    the demonstration mostly still succeeds (measured: 5/8 and 8/8 on libero_object_0)."""
    parts = [{"hesitate_low": 0.0, "hesitate_high": 0.0}, {"drift_low": 0.0, "drift_high": 0.0}]
    jobs = [("libero_object_0", 1000 + i, True, "drift_hesitant", 0, p) for p in parts for i in range(4)]
    out = _demos(jobs)
    drift_only, hesitation_only = out[:4], out[4:]
    assert sum(o["success"] for o in drift_only) >= 2
    assert sum(o["success"] for o in hesitation_only) >= 3


def test_tremor_makes_transport_rougher_and_is_kept_whatever_its_outcome():
    jobs = [("libero_object_0", 1000 + i, d, "tremor") for i in range(2) for d in (False, True)]
    out = _demos(jobs)
    fps = 20.0

    def transport_sparc(o):
        motion = o["action"][o["phase"] == Phase.TRANSPORT, :3]
        return sparc(np.linalg.norm(motion, axis=1), fps)

    for clean, shaky in zip(out[0::2], out[1::2]):
        assert transport_sparc(shaky) < transport_sparc(clean) - 0.5
    # Generation keeps a successful tremor demonstration on its first seed (a defect that
    # must fail would be re-drawn, and with one attempt would raise).
    succeeded = next(i for i, o in enumerate(out[1::2]) if o["success"])
    with mp.get_context("spawn").Pool(1) as pool:
        _, truth = pool.apply(simulate_demo, (load_task("libero_object_0"), 1000 + succeeded, True, "tremor", 0, 1))
    assert truth["success"] and truth["defect"] == "tremor" and not truth["rejected_seeds"]


def test_defect_parameters_are_checked():
    task = load_task("libero_object_0")
    assert make_defect("tremor", task, high=0.4).high == 0.4
    with pytest.raises(ValueError, match=r"no parameter 'strength'; its parameters are \['high', 'low', 'rho'\]"):
        make_defect("tremor", task, strength=1.0)
