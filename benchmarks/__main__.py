"""``python -m benchmarks [--quick] [--json] [--steps N]``."""

from .run import main

raise SystemExit(main())
