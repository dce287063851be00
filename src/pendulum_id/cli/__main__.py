"""``python -m pendulum_id.cli``: the command line."""

import sys

from pendulum_id.cli import main

sys.exit(main())
