"""`python -m coordinator` is the `tlswarm` command."""

import sys

from coordinator.cli import main

sys.exit(main())
