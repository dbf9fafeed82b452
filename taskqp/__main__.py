"""``python -m taskqp``: the same command as ``taskqp``."""

import sys

from .cli import main

sys.exit(main())
