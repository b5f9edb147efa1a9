"""`python -m tlswarm.coordinator` is the `tlswarm` command (as is `python -m tlswarm`)."""

import sys

from tlswarm.coordinator.cli import main

sys.exit(main())
