"""Command-line entry points, one module per `phasecure` subcommand."""

import logging


def quiet_lerobot() -> None:
    """Silence LeRobot's start-up warning about an unloadable video decoder: this tool
    never decodes video, and the multi-page traceback buries the output."""
    logging.getLogger("lerobot.utils.import_utils").setLevel(logging.ERROR)
