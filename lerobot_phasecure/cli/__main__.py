"""`python -m lerobot_phasecure.cli`."""

import sys

from lerobot_phasecure.cli import main

sys.exit(main())
