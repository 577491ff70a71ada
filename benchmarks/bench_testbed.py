"""Speed of the LIBERO testbed.

0. The control step: milliseconds per control step of robosuite's own `step` against the
   testbed's `FastStepper` (the same physics bit for bit) on the same scripted-expert
   rollouts in one process, and both against the physics floor: `mj_step` alone, 25
   sub-steps per control step, replayed from the very states those rollouts visited.
1. Raw simulator steps per second against steps per second inside the evaluator's loop
   with a policy attached (the scripted expert, and a 2x256 MLP standing in for the
   trained policy). The evaluator's own overhead (observation building, phase tracking,
   bookkeeping) is the rollout time not spent in the simulator or the policy.
2. Parallel evaluation: throughput of N rollouts with 2 warm worker processes against 1,
   and the one-off start-up (process spawn, imports, environment creation) reported apart.
3. Demonstration generation: wall time of `phasecure generate` for one task's episodes.
4. Batched evaluation, whether it would pay: a trained `phase_mlp` checkpoint's `act` on one
   frame against one batched call on 30 frames (the 30 rollouts of a cell in lock-step),
   per frame, and whether the batched actions equal the single-frame ones bit for bit.

    .venv/bin/python benchmarks/bench_testbed.py                 # everything
    .venv/bin/python benchmarks/bench_testbed.py --skip-generate # parts 0 to 2
    .venv/bin/python benchmarks/bench_testbed.py --step-only     # part 0 only
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time

import numpy as np


class MLPPolicy:
    """Untrained 2x256 tanh MLP on observation.state + phase one-hot: realistic act() cost."""

    def __init__(self):
        import torch

        torch.set_num_threads(1)
        torch.manual_seed(0)
        self.torch = torch
        self.net = torch.nn.Sequential(
            torch.nn.Linear(14 + 4, 256), torch.nn.ReLU(), torch.nn.Linear(256, 256), torch.nn.ReLU(),
            torch.nn.Linear(256, 4), torch.nn.Tanh(),
        )  # fmt: skip

    def reset(self):
        pass

    def act(self, obs):
        x = np.concatenate([obs["observation.state"], np.eye(4, dtype=np.float32)[int(obs["observation.phase"][0])]])
        with self.torch.inference_mode():
            return self.net(self.torch.from_numpy(x)[None])[0].numpy()


def bench_step(task_name: str, rollouts: int) -> None:
    import mujoco

    from lerobot_phasecure.testbed.config import load_task
    from lerobot_phasecure.testbed.env import LiberoPickPlaceEnv
    from lerobot_phasecure.testbed.expert import ScriptedExpert
    from lerobot_phasecure.testbed.rollout import run_episode
    from lerobot_phasecure.testbed.seeds import eval_seed

    task = load_task(task_name)
    per_step, outcomes, snapshots = {}, {}, []
    for fast in (False, True):
        env = LiberoPickPlaceEnv(task, fast_step=fast)
        # One untimed rollout first: imports, jit compilation and caches are not the step's cost.
        run_episode(env, ScriptedExpert(task), eval_seed(98, 0), record=False)
        env.sim_time, env.sim_steps = 0.0, 0
        if fast:
            model, data = env._env.env.sim.model._model, env._env.env.sim.data._data
            spec = mujoco.mjtState.mjSTATE_INTEGRATION
            inner_step = LiberoPickPlaceEnv._step_sim

            def recording_step(self, delta, gripper, _inner=inner_step):
                snap = np.empty(mujoco.mj_stateSize(model, spec))
                mujoco.mj_getState(model, data, snap, spec)
                snapshots.append(snap)
                return _inner(self, delta, gripper)

            env._step_sim = recording_step.__get__(env)
        outcomes[fast] = []
        for i in range(rollouts):
            ep = run_episode(env, ScriptedExpert(task), eval_seed(99, i), record=False)
            outcomes[fast].append((ep.success, env.steps))
        per_step[fast] = env.sim_time / env.sim_steps
        if fast:
            # The floor: mj_step alone from every state the fast rollouts stepped from,
            # with the controls the step applied there (the recorded state includes ctrl).
            scratch = mujoco.MjData(model)
            substeps = env._stepper.n_substeps
            t0 = time.perf_counter()
            for snap in snapshots:
                mujoco.mj_setState(model, scratch, snap, spec)
                for _ in range(substeps):
                    mujoco.mj_step(model, scratch)
            floor = (time.perf_counter() - t0) / len(snapshots)
        env.close()
    same = "identical" if outcomes[False] == outcomes[True] else "DIFFERENT"
    print(
        f"[0] {task_name}: ms per control step over {sum(n for _, n in outcomes[True])} expert steps "
        f"({rollouts} rollouts, outcomes {same}): robosuite step {1e3 * per_step[False]:.2f}, "
        f"fast step {1e3 * per_step[True]:.2f} ({per_step[False] / per_step[True]:.2f}x fewer ms); "
        f"mj_step floor {1e3 * floor:.2f} (stock {per_step[False] / floor:.2f}x the floor, "
        f"fast {per_step[True] / floor:.2f}x)"
    )


def bench_overhead(task_name: str, rollouts: int) -> None:
    from lerobot_phasecure.testbed.config import load_task
    from lerobot_phasecure.testbed.env import LiberoPickPlaceEnv
    from lerobot_phasecure.testbed.expert import ScriptedExpert
    from lerobot_phasecure.testbed.rollout import run_episode
    from lerobot_phasecure.testbed.seeds import eval_seed

    task = load_task(task_name)
    env = LiberoPickPlaceEnv(task)
    # Raw: LIBERO's own step with a fixed 7-D action, no wrapper at all.
    env.reset(eval_seed(99, 0))
    raw_env = env._env
    action = np.zeros(7)
    n_raw = 300
    t0 = time.perf_counter()
    for _ in range(n_raw):
        raw_env.step(action)
    raw_rate = n_raw / (time.perf_counter() - t0)
    print(
        f"[1] {task_name}: raw LIBERO step, arm idle {raw_rate:7.1f} steps/s "
        f"({1000 / raw_rate:.2f} ms/step, {n_raw} steps)"
    )
    for label, policy, horizon in (("scripted expert", ScriptedExpert(task), None), ("2x256 MLP", MLPPolicy(), 150)):
        sim0, steps0, policy_s = env.sim_time, env.sim_steps, 0.0
        t0 = time.perf_counter()
        for i in range(rollouts):
            ep = run_episode(env, policy, eval_seed(99, i), horizon=horizon, record=False)
            policy_s += ep.policy_seconds
        wall = time.perf_counter() - t0
        sim, steps = env.sim_time - sim0, env.sim_steps - steps0
        rate = steps / wall
        overhead = (wall - sim - policy_s) / wall
        # Contact-rich manipulation steps cost more than the idle steps above, so the
        # like-for-like raw figure is the simulator's own rate inside the same rollouts.
        print(
            f"[1] {task_name}: evaluator + {label:15s} {rate:7.1f} steps/s over {steps} steps; simulator alone in "
            f"these rollouts {steps / sim:7.1f} steps/s; time: simulator {100 * sim / wall:.1f}%, "
            f"policy {100 * policy_s / wall:.1f}%, evaluator overhead {100 * overhead:.2f}%"
        )
    env.close()


def bench_workers(task_name: str, rollouts: int) -> None:
    """Rollout throughput of 1 and 2 warm workers, and the one-off cost of starting them."""
    import multiprocessing as mp

    from lerobot_phasecure.testbed import evaluate as ev
    from lerobot_phasecure.testbed.config import load_task
    from lerobot_phasecure.testbed.seeds import eval_seed

    task = load_task(task_name)
    jobs = [(i, eval_seed(7, i), None, True) for i in range(rollouts)]
    walls = {}
    for workers in (1, 2):
        t0 = time.perf_counter()
        with mp.get_context("spawn").Pool(
            workers, initializer=ev._init_worker, initargs=(task, ev.expert_factory(task))
        ) as pool:
            pool.map(ev._rollout, jobs[:workers], chunksize=1)  # warm-up: every worker built
            startup = time.perf_counter() - t0
            t1 = time.perf_counter()
            out = pool.map(ev._rollout, jobs, chunksize=1)
            walls[workers] = time.perf_counter() - t1
        steps = sum(o[2] for o in out)
        successes = sum(o[1] for o in out)
        print(
            f"[2] {task_name}: {workers} worker(s): start-up + 1st rollout {startup:5.1f} s; then {rollouts} "
            f"rollouts in {walls[workers]:5.1f} s = {steps / walls[workers]:6.1f} steps/s, "
            f"{successes}/{rollouts} success"
        )
    print(
        f"[2] speed-up of 2 warm workers over 1: {walls[1] / walls[2]:.2f}x (os.cpu_count()={os.cpu_count()}, "
        f"load average {os.getloadavg()[0]:.1f})"
    )


def bench_generate(task_name: str, episodes: int, defective: int) -> None:
    from lerobot_phasecure.testbed.generate import GenerateConfig, generate

    out = tempfile.mkdtemp(prefix="phasecure_bench_gen_")
    try:
        t0 = time.perf_counter()
        generate(GenerateConfig(tasks=[task_name], output_dir=out, num_episodes=episodes, num_defective=defective,
                                num_workers=2, progress=False))  # fmt: skip
        wall = time.perf_counter() - t0
        print(f"[3] generate {task_name}: {episodes} episodes ({defective} defective), 2 workers: {wall:.1f} s wall "
              f"({wall / episodes:.2f} s/episode)")  # fmt: skip
    finally:
        shutil.rmtree(out, ignore_errors=True)


def bench_batched_policy(dataset: str) -> None:
    import torch

    from lerobot_phasecure.policies.phase_mlp.training import train_policy
    from lerobot_phasecure.testbed.checkpoint_policy import CheckpointPolicy

    if not os.path.isdir(dataset):
        print(f"[4] skipped: no dataset at {dataset} to train a checkpoint on (pass --dataset)")
        return
    torch.set_num_threads(1)
    out = tempfile.mkdtemp(prefix="phasecure_bench_ckpt_")
    try:
        ckpt = train_policy(dataset, list(range(20)), seed=0, output_dir=out, epochs=3, batch_size=256, num_threads=1)
        policy = CheckpointPolicy(ckpt)
        rng = np.random.default_rng(0)
        frames = [
            {"observation.state": rng.normal(size=14).astype(np.float32), "observation.phase": np.array([i % 4])}
            for i in range(30)
        ]
        single = np.stack([policy.act(f) for f in frames])
        t0 = time.perf_counter()
        for _ in range(20):
            for f in frames:
                policy.act(f)
        one = (time.perf_counter() - t0) / (20 * len(frames))
        with torch.inference_mode():
            batch = {k: torch.as_tensor(np.stack([np.asarray(f[k]) for f in frames])) for k in policy.input_keys}
            t0 = time.perf_counter()
            for _ in range(20):
                batched = policy.postprocessor(policy.policy.select_action(policy.preprocessor(batch))).numpy()
            many = (time.perf_counter() - t0) / 20
        diff = float(np.abs(batched - single).max())
        print(
            f"[4] policy act: {1e3 * one:.3f} ms per frame one at a time; one call on 30 frames {1e3 * many:.3f} ms "
            f"({1e3 * many / 30:.3f} ms per frame); batched actions {'equal' if diff == 0 else 'differ'} from "
            f"single-frame ones (max |diff| {diff:.2g})"
        )
    finally:
        shutil.rmtree(out, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="libero_object_0")
    parser.add_argument("--rollouts", type=int, default=6, help="rollouts per overhead measurement")
    parser.add_argument("--worker-rollouts", type=int, default=8, help="rollouts per worker-count measurement")
    parser.add_argument("--episodes", type=int, default=80)
    parser.add_argument("--defective", type=int, default=64)
    parser.add_argument("--skip-generate", action="store_true")
    parser.add_argument("--step-tasks", default="libero_object_0,libero_spatial_0,libero_goal_8",
                        help="tasks for part 0, comma-separated")  # fmt: skip
    parser.add_argument("--step-only", action="store_true", help="part 0 only")
    parser.add_argument("--dataset", default="outputs/datasets/early_release-n80-c16-seed0-noise0.3-v1/libero_object_0",
                        help="a generated dataset to train part 4's checkpoint on")  # fmt: skip
    args = parser.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    for task in args.step_tasks.split(","):
        bench_step(task, args.rollouts)
    if args.step_only:
        return
    bench_overhead(args.task, args.rollouts)
    bench_workers(args.task, args.worker_rollouts)
    if not args.skip_generate:
        bench_generate(args.task, args.episodes, args.defective)
    bench_batched_policy(args.dataset)


if __name__ == "__main__":
    main()
