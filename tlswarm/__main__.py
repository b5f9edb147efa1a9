"""`python -m tlswarm` is the `tlswarm` command."""

import sys

from tlswarm.coordinator.cli import main

sys.exit(main())
