"""What LeRobot's plugin discovery triggers: registration of everything this package adds."""

from __future__ import annotations


def register() -> None:
    """Register the policy, the environment and the dataset filter with LeRobot.

    Each part registers itself on import; a part whose optional dependency is missing is
    skipped so that the curation engine still works.
    """
