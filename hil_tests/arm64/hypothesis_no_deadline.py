"""pytest plugin for the arm64 runs (``-p hypothesis_no_deadline``, see ci.sh).

Hypothesis's default 200 ms deadline per example is a timing check; under qemu-user emulation
on a shared host a single example can take longer with nothing wrong in the code. Explicit
``@settings(deadline=...)`` in a test still wins.
"""

from hypothesis import settings

settings.register_profile("arm64-emulated", deadline=None)
settings.load_profile("arm64-emulated")
