"""`python -m coordinator` is the `tlswarm` command."""

import sys

from tlswarm.coordinator.cli import main

sys.exit(main())
