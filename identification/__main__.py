"""``python -m identification LOG [...]`` (replay) or ``python -m identification worker``."""

import sys

from .cli import main

sys.exit(main())
