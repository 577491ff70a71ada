"""The package as a user installs it from a wheel: its task and experiment configs ship
inside it, so the commands that read them work outside the repository."""

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel_site(tmp_path_factory) -> Path:
    """The project's wheel, built from a copy of its sources (the build leaves nothing in the
    repository) and unpacked as pip would install it."""
    out = tmp_path_factory.mktemp("wheel")
    source = out / "source"
    for part in ("lerobot_phasecure", "lerobot_policy_phasecure"):
        shutil.copytree(REPO / part, source / part, ignore=shutil.ignore_patterns("__pycache__"))
    for part in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / part, source / part)
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "--no-build-isolation", "-q", "-w", str(out)],
        check=True,
        capture_output=True,
        timeout=300,
        cwd=out,
    )
    (wheel,) = out.glob("lerobot_policy_phasecure-*.whl")
    site = out / "site"
    with zipfile.ZipFile(wheel) as archive:
        archive.extractall(site)
    return site


def run_from(site: Path, *args: str) -> subprocess.CompletedProcess:
    """Python with the unpacked wheel first on the path, away from the repository."""
    env = {**os.environ, "PYTHONPATH": str(site)}
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, env=env, cwd=site.parent, timeout=300
    )


def test_the_wheel_ships_the_task_and_experiment_configs(wheel_site):
    assert sorted(p.name for p in (wheel_site / "lerobot_phasecure" / "configs" / "tasks").glob("*.json")) == [
        "libero_goal_8.json",
        "libero_object_0.json",
        "libero_spatial_0.json",
    ]
    proc = run_from(
        wheel_site,
        "-c",
        "import lerobot_phasecure.testbed.config as c, lerobot_phasecure.experiments.config as e;"
        "print('OUT', c.__file__); print('OUT', c.available_tasks()); print('OUT', e.load_experiment('paper').name)",
    )
    assert proc.returncode == 0, proc.stderr
    location, tasks, experiment = [line[4:] for line in proc.stdout.splitlines() if line.startswith("OUT ")]
    assert location.startswith(str(wheel_site))  # the wheel's copy, not the repository's
    assert tasks == "['libero_goal_8', 'libero_object_0', 'libero_spatial_0']" and experiment == "paper"


def test_phasecure_generate_help_works_from_the_wheel(wheel_site):
    proc = run_from(wheel_site, "-m", "lerobot_phasecure.cli", "generate", "--help")
    assert proc.returncode == 0, proc.stderr
    assert "--tasks" in proc.stdout and "libero_object_0" in proc.stdout
