"""Render the HTML report of an SO-101-shaped dataset in a real headless browser and save a
screenshot, to look at it as a person would (not part of `make test`).

    apt-get install -y chromium
    .venv/bin/python tools/render_report.py --output=outputs/report_check
"""

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

from lerobot_phasecure.engine.synthetic import make_episodes, write_dataset


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--output", default="outputs/report_check")
    parser.add_argument("--browser", default=shutil.which("chromium") or "chromium")
    args = parser.parse_args()
    out = Path(args.output).resolve()
    root = out / "so101_rest_closed"
    if not root.exists():
        episodes = make_episodes(
            16,
            num_defective=4,
            never_grasp=1,
            seed=11,
            joint_space=True,
            gripper_profile="rest_closed",
            transport_frames=(30, 60),
        )
        write_dataset(episodes, root, repo_id="someone/so101_rest_closed", with_phase_labels=False)
    scores = out / "scores"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "lerobot_phasecure.cli",
            "score",
            f"--dataset.root={root}",
            f"--output={scores}",
            "--curation.strategy=uniform",
            "--curation.metric=gripper_timing",
        ],
        check=True,
    )
    png = out / "report.png"
    subprocess.run(
        [
            args.browser,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            f"--user-data-dir={out / '.chrome'}",
            f"--screenshot={png}",
            "--window-size=1280,4200",
            f"file://{scores.with_suffix('.html')}",
        ],
        check=True,
    )
    print(f"screenshot: {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
