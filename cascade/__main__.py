"""``python -m cascade``."""

import sys

from pneutrunk.cascade.cli import main

sys.exit(main())
