"""`python -m ebca`: the same command line as `ebca`."""

import sys

from ebca.cli import main

sys.exit(main())
