"""`python -m appl` is the `appl` command."""

import sys

from appl.cli import main

sys.exit(main())
