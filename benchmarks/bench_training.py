"""Training speed of the phase_mlp policy: the in-process trainer against stock `lerobot-train`.

Both train the same model with the same loss, optimiser and batch size on the same dataset
for the same number of optimiser steps. Reported:
  - wall time of each (the lerobot-train figure includes its start-up, measured separately
    with a one-step run and also subtracted), and the ratio;
  - the in-process trainer's wall time for the full schedule (default 300 epochs on 60
    episodes of ~300 frames), against the target of well under a minute on 2 cores;
  - the policy's inference time per step through `CheckpointPolicy.act` (pre-processor,
    MLP, post-processor), against the environment's step time (measured when --env_task
    names a testbed task and LIBERO is installed; PROTOCOL.md reports 9-15 ms).

    .venv/bin/python benchmarks/bench_training.py               # synthetic 60 x ~300 frames
    .venv/bin/python benchmarks/bench_training.py --dataset_root data/libero_object_0

Run with the machine otherwise idle: the figures are wall times.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("CUDA_VISIBLE_DEVICES", "")

import numpy as np
import torch

from lerobot_phasecure.policies.phase_mlp.training import SUMMARY_FILENAME, load_frames, train_policy
from lerobot_phasecure.testbed.checkpoint_policy import CheckpointPolicy


def synthetic_dataset(root: Path, num_episodes: int, seed: int) -> Path:
    """`num_episodes` clean synthetic pick-and-place episodes of ~300 frames each."""
    from lerobot_phasecure.engine.synthetic import make_episodes, write_dataset

    episodes = make_episodes(
        num_episodes,
        seed=seed,
        descend_frames=40,
        lift_frames=40,
        pregrasp_frames=(100, 120),
        transport_frames=(100, 120),
    )
    return write_dataset(episodes, root, ground_truth=False)


def lerobot_train(dataset_root: Path, steps: int, batch_size: int, output_dir: Path, threads: int) -> float:
    """Wall seconds of a `lerobot-train` subprocess for `steps` optimiser steps."""
    exe = Path(sys.executable).parent / "lerobot-train"
    cmd = [
        str(exe), "--policy.type=phase_mlp", "--dataset.repo_id=local/bench", f"--dataset.root={dataset_root}",
        "--policy.device=cpu", f"--steps={steps}", f"--batch_size={batch_size}", "--trackio.enable=false",
        f"--output_dir={output_dir}", "--policy.push_to_hub=false", "--num_workers=0", f"--save_freq={steps}",
        f"--log_freq={max(1, steps // 4)}", "--seed=0",
    ]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    start = time.perf_counter()
    result = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if result.returncode != 0:
        raise RuntimeError(f"lerobot-train failed:\n{result.stderr[-3000:]}")
    return wall


def inference_ms(checkpoint: Path, dataset_root: Path, repeats: int) -> float:
    """Mean milliseconds of one `CheckpointPolicy.act` call on recorded frames."""
    policy = CheckpointPolicy(checkpoint)
    keys = policy.input_keys
    frames, _ = load_frames(dataset_root, keys, None)
    n = len(next(iter(frames.values())))
    observations = [{k: frames[k][i % n] for k in keys} for i in range(repeats)]
    for obs in observations[:50]:
        policy.act(obs)
    start = time.perf_counter()
    for obs in observations:
        policy.act(obs)
    return (time.perf_counter() - start) / repeats * 1e3


def env_step_ms(task_name: str, steps: int) -> float:
    """Mean milliseconds of one testbed environment step (zero motion, gripper open)."""
    from lerobot_phasecure.testbed.config import load_task
    from lerobot_phasecure.testbed.env import LiberoPickPlaceEnv

    env = LiberoPickPlaceEnv(load_task(task_name))
    try:
        env.reset(0)
        action = np.array([0.0, 0.0, 0.0, -1.0], dtype=np.float32)
        start = time.perf_counter()
        for _ in range(steps):
            env.step(action)
        return (time.perf_counter() - start) / steps * 1e3
    finally:
        env.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dataset_root", type=Path, default=None, help="dataset to train on (default: synthetic)")
    parser.add_argument("--episodes", type=int, default=60, help="synthetic episodes to generate")
    parser.add_argument("--epochs", type=int, default=300, help="epochs of the full in-process run")
    parser.add_argument("--batch_size", type=int, default=256)
    parser.add_argument("--compare_epochs", type=int, default=5, help="epochs of the head-to-head (sets the steps)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads for both trainers")
    parser.add_argument("--inference_steps", type=int, default=2000)
    parser.add_argument("--env_task", default=None, help="testbed task whose env step to time, e.g. libero_object_0")
    parser.add_argument("--skip_full", action="store_true", help="skip the full-schedule in-process run")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    with tempfile.TemporaryDirectory(prefix="bench_training_") as tmp:
        tmp = Path(tmp)
        root = args.dataset_root
        if root is None:
            start = time.perf_counter()
            root = synthetic_dataset(tmp / "dataset", args.episodes, seed=0)
            print(f"synthetic dataset: {args.episodes} episodes written in {time.perf_counter() - start:.1f} s")
        frames, episode_index = load_frames(root, ["action"], None)
        num_frames, num_eps = len(episode_index), len(np.unique(episode_index))
        steps_per_epoch = -(-num_frames // args.batch_size)
        print(f"dataset {root}: {num_eps} episodes, {num_frames} frames; batch {args.batch_size}, "
              f"{steps_per_epoch} steps/epoch; torch threads {args.threads}, {os.cpu_count()} CPUs")  # fmt: skip

        results: dict[str, float] = {}
        start = time.perf_counter()
        ckpt = train_policy(root, seed=0, output_dir=tmp / "inproc_cmp", epochs=args.compare_epochs,
                            batch_size=args.batch_size, num_threads=args.threads)  # fmt: skip
        results["inproc_wall_s"] = time.perf_counter() - start
        steps = json.loads((tmp / "inproc_cmp" / SUMMARY_FILENAME).read_text())["optimizer_steps"]
        results["lerobot_wall_s"] = lerobot_train(root, steps, args.batch_size, tmp / "lerobot_cmp", args.threads)
        results["lerobot_startup_s"] = lerobot_train(root, 1, args.batch_size, tmp / "lerobot_one", args.threads)
        lerobot_loop = max(results["lerobot_wall_s"] - results["lerobot_startup_s"], 1e-9)
        inproc_train = json.loads((tmp / "inproc_cmp" / SUMMARY_FILENAME).read_text())["train_s"]
        print(f"\nhead-to-head, {steps} optimiser steps ({args.compare_epochs} epochs) at batch {args.batch_size}:")
        per_step = lerobot_loop / steps * 1e3
        print(
            f"  lerobot-train     wall {results['lerobot_wall_s']:7.2f} s   (start-up alone, 1-step run: "
            f"{results['lerobot_startup_s']:.2f} s; loop ~{lerobot_loop:.2f} s = {per_step:.2f} ms/step)"
        )
        print(
            f"  in-process        wall {results['inproc_wall_s']:7.2f} s   (loop {inproc_train:.2f} s = "
            f"{inproc_train / steps * 1e3:.2f} ms/step)"
        )
        print(f"  ratio lerobot-train / in-process: wall {results['lerobot_wall_s'] / results['inproc_wall_s']:.1f}x, "
              f"loop only {lerobot_loop / inproc_train:.1f}x")  # fmt: skip

        if not args.skip_full:
            start = time.perf_counter()
            ckpt = train_policy(root, seed=0, output_dir=tmp / "inproc_full", epochs=args.epochs,
                                batch_size=args.batch_size, num_threads=args.threads)  # fmt: skip
            full = time.perf_counter() - start
            summary = json.loads((tmp / "inproc_full" / SUMMARY_FILENAME).read_text())
            print(
                f"\nin-process full schedule: {args.epochs} epochs, {summary['optimizer_steps']} steps on {num_eps} "
                f"episodes / {num_frames} frames: {full:.1f} s wall (final loss {summary['final_loss']:.3g})"
            )
            extrapolated = results["lerobot_startup_s"] + lerobot_loop / steps * summary["optimizer_steps"]
            print(f"  lerobot-train for the same steps, extrapolated from its loop rate: ~{extrapolated:.0f} s")

        ms = inference_ms(ckpt, root, args.inference_steps)
        print(f"\npolicy inference (CheckpointPolicy.act, one frame, pre+MLP+post): {ms:.3f} ms/step")
        if args.env_task:
            print(f"testbed env step ({args.env_task}): {env_step_ms(args.env_task, 200):.2f} ms/step")
        else:
            print("testbed env step: not measured (pass --env_task); PROTOCOL.md measured 9-15 ms on one core")
    return 0


if __name__ == "__main__":
    sys.exit(main())
