"""`python -m rest2rest`: the CLI through whichever Python runs it (the workflow's rules use this)."""

import sys

from .cli import main

sys.exit(main())
