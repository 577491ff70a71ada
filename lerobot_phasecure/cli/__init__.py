"""The `phasecure` command: one subcommand per job, each a thin `main(cfg)` over the library.

Every subcommand parses its own draccus configuration, so `phasecure SUB --help` lists and
explains every option of SUB.
"""

from __future__ import annotations

import importlib
import logging
import os
import sys

from lerobot_phasecure.engine.errors import UsageError

# name -> ("module:function", one-line help). Modules are imported only when their
# subcommand runs, so `phasecure score` does not pay for importing the simulator.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "score": ("lerobot_phasecure.cli.score:main", "score every episode of a LeRobotDataset"),
    "curate": ("lerobot_phasecure.cli.curate:main", "write a curated copy of a LeRobotDataset"),
    "select": ("lerobot_phasecure.cli.select:main", "choose a metric per phase from a few labelled episodes"),
    "report": ("lerobot_phasecure.cli.report:main", "write an HTML report of a scores table"),
    "train": (
        "lerobot_phasecure.policies.phase_mlp.training:main",
        "train the phase_mlp policy on a dataset (or its kept episodes)",
    ),
    "reproduce": ("lerobot_phasecure.cli.reproduce:main", "run or resume an experiment and write its tables"),
    "demo": ("lerobot_phasecure.cli.demo:main", "the main job on its embedded default"),
    "generate": ("lerobot_phasecure.testbed.generate:main", "write contaminated LIBERO demonstration datasets"),
    "eval": ("lerobot_phasecure.testbed.evaluate:main", "closed-loop success rate of a saved policy in LIBERO"),
}


def quiet_lerobot() -> None:
    """Silence LeRobot's start-up warning about an unloadable video decoder: this tool
    never decodes video, and the multi-page traceback buries the output."""
    logging.getLogger("lerobot.utils.import_utils").setLevel(logging.ERROR)


def _usage() -> str:
    width = max(map(len, SUBCOMMANDS))
    lines = ["usage: phasecure SUBCOMMAND [--option=value ...]", "", "subcommands:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in SUBCOMMANDS.items()]
    lines += [
        "",
        "`phasecure SUBCOMMAND --help` explains every option of SUBCOMMAND.",
        "Bad input prints one `error:` line (exit status 2); --debug or PHASECURE_DEBUG=1 adds the traceback.",
    ]
    return "\n".join(lines)


def _input_errors() -> tuple[type[BaseException], ...]:
    """The exceptions that mean bad input, not a bug (imported only when a subcommand
    fails: `phasecure --help` must not pay for the filter's numpy or for draccus)."""
    errors: list[type[BaseException]] = [UsageError, FileExistsError]
    try:
        from lerobot_phasecure.integration.filter import FilterError

        errors.append(FilterError)
    except ImportError:  # pragma: no cover - the filter needs LeRobot
        pass
    try:
        from draccus.utils import DecodingError, ParsingError

        errors += [DecodingError, ParsingError]
    except ImportError:  # pragma: no cover - older draccus
        pass
    return tuple(errors)


def main(argv: list[str] | None = None) -> int:
    """Run a subcommand. Bad input prints one `error:` line and returns 2 (with its
    traceback when `--debug` is given or PHASECURE_DEBUG=1); other failures raise."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = os.environ.get("PHASECURE_DEBUG", "") not in ("", "0", "false")
    if "--debug" in argv or "--debug=true" in argv:
        debug = True
        argv = [a for a in argv if a not in ("--debug", "--debug=true")]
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
    try:
        result = func()
    except _input_errors() as err:
        if debug:
            raise
        message = " ".join(str(err).split()) or type(err).__name__
        print(f"error: {message}", file=sys.stderr)
        return 2
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
