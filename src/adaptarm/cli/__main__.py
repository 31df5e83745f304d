"""``python -m adaptarm.cli``: the console script."""

import sys

from adaptarm.cli import main

sys.exit(main())
