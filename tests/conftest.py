"""Test-wide settings: hypothesis runs derandomized (the same examples on every machine, so CI results do not
depend on luck); ``HYPOTHESIS_PROFILE=explore`` draws fresh random examples for a search session."""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("default", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
