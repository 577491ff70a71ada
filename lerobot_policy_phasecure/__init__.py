"""Entry point that LeRobot imports at start-up (its plugin discovery imports every
installed distribution whose name begins with ``lerobot_policy_``).

Importing it registers, with stock LeRobot, the ``phase_mlp`` policy, the LIBERO testbed
environment and the ``--dataset.filter`` curation options. The library lives in
``lerobot_phasecure``.
"""

from lerobot_phasecure.integration.plugin import register

register()
