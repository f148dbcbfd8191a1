"""``python -m designer ...``: the same command line as ``designer ...``."""

import sys

from designer.cli import main

sys.exit(main())
