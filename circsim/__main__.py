"""`python -m circsim`: the command line, as the `circsim` script runs it (circsim.cli)."""

import sys

from circsim.cli import main

sys.exit(main())
