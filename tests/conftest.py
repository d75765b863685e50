"""Shared test settings: hypothesis without per-example deadlines (the 2-core CI machine is shared and
timings vary), and a fixed derandomised profile so property tests are reproducible."""

from hypothesis import settings

settings.register_profile("tcmdp", deadline=None, derandomize=True, print_blob=True)
settings.load_profile("tcmdp")
