"""What LeRobot's plugin discovery triggers: registration of everything this package adds."""

from __future__ import annotations

import logging
import sys

from lerobot_phasecure.integration import filter as dataset_filter

logger = logging.getLogger(__name__)


def register() -> None:
    """Register the policy, the environment and the dataset filter with LeRobot.

    Each part registers itself on import; a part whose optional dependency is missing is
    skipped so that the curation engine still works. On a LeRobot outside the supported
    range (0.7.x) nothing is registered: a command line that asks for one of the parts
    stops with the reason (LeRobot only logs plugin import errors, and the user would
    otherwise see a bare 'unrecognized arguments' or 'unknown choice').
    """
    message = dataset_filter.unsupported_lerobot_message(dataset_filter._lerobot_version())
    if message is not None:
        if _asks_for_plugin(sys.argv[1:]):
            raise SystemExit(f"error: {message}")
        logger.warning("lerobot-phasecure not registered: %s", message)
        return
    # The policy and the environment import LeRobot (and gymnasium): imported here, after
    # the version check, each skipped with a warning when it cannot be imported.
    try:
        # Registers `--policy.type=phase_mlp` (PreTrainedConfig.register_subclass on import).
        from lerobot_phasecure.policies.phase_mlp import configuration_phase_mlp  # noqa: F401
    except ImportError as e:  # lerobot missing or incompatible
        logger.warning("phase_mlp policy not registered: %s", e)
    try:
        # Registers `--env.type=phasecure_libero` (LIBERO itself is imported only when an env is built).
        from lerobot_phasecure.testbed import lerobot_env  # noqa: F401
    except ImportError as e:
        logger.warning("phasecure_libero environment not registered: %s", e)
    _install_filter()


def _install_filter() -> None:
    """Add `--dataset.filter*` to lerobot-train. On an unsupported LeRobot, a command line
    that uses the filter stops with the reason (LeRobot only logs plugin import errors, and
    the user would otherwise see a bare 'unrecognized arguments')."""
    try:
        dataset_filter.install()
    except RuntimeError as err:
        if any(arg.startswith("--dataset.filter") for arg in sys.argv[1:]):
            raise SystemExit(f"error: {err}") from None
        logger.warning("--dataset.filter not available: %s", err)


def _asks_for_plugin(args: list[str]) -> bool:
    """Whether a command line uses something this package registers."""
    pairs = {"--policy.type": "phase_mlp", "--env.type": "phasecure_libero"}
    for i, arg in enumerate(args):
        if arg.startswith("--dataset.filter"):
            return True
        name, _, value = arg.partition("=")
        if not value and i + 1 < len(args):
            value = args[i + 1]
        if pairs.get(name) == value:
            return True
    return False
