"""Hypothesis profiles: the suite draws the same examples on every run (`derandomize`), so a run
passes or fails for its code, not for its luck; `HYPOTHESIS_PROFILE=explore python -m pytest`
draws new random examples each run to look for failures (add what it finds as an `@example`)."""

import os

from hypothesis import settings

settings.register_profile("suite", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "suite"))
