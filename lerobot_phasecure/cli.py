"""The `phasecure` command: one subcommand per job, each a thin `main(cfg)` over the library.

Every subcommand parses its own draccus configuration, so `phasecure SUB --help` lists and
explains every option of SUB.
"""

from __future__ import annotations

import importlib
import sys

# name -> ("module:function", one-line help). Modules are imported only when their
# subcommand runs, so `phasecure score` does not pay for importing the simulator.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "score": ("lerobot_phasecure.scripts.score:main", "score every episode of a LeRobotDataset"),
    "curate": ("lerobot_phasecure.scripts.curate:main", "write a curated copy of a LeRobotDataset"),
    "report": ("lerobot_phasecure.scripts.report:main", "write an HTML report of a scores table"),
    "train": ("lerobot_phasecure.training:main", "train the phase_mlp policy on a dataset (or its kept episodes)"),
    "reproduce": ("lerobot_phasecure.scripts.reproduce:main", "run or resume an experiment and write its tables"),
    "demo": ("lerobot_phasecure.scripts.demo:main", "the main job on its embedded default"),
    "generate": ("lerobot_phasecure.testbed.generate:main", "write contaminated LIBERO demonstration datasets"),
    "eval": ("lerobot_phasecure.testbed.evaluate:main", "closed-loop success rate of a saved policy in LIBERO"),
}


def _usage() -> str:
    width = max(map(len, SUBCOMMANDS))
    lines = ["usage: phasecure SUBCOMMAND [--option=value ...]", "", "subcommands:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in SUBCOMMANDS.items()]
    lines += ["", "`phasecure SUBCOMMAND --help` explains every option of SUBCOMMAND."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        print(f"phasecure: unknown subcommand {name!r}.\n\n{_usage()}", file=sys.stderr)
        return 2
    module_name, func_name = SUBCOMMANDS[name][0].split(":")
    func = getattr(importlib.import_module(module_name), func_name)
    # draccus reads sys.argv; give it the subcommand's own arguments.
    sys.argv = [f"phasecure {name}", *rest]
    result = func()
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
