"""pytest plugin for the arm64 runs (``-p hypothesis_no_deadline``, see ci.sh).

Hypothesis's default 200 ms deadline per example is a timing check; under qemu-user emulation
on a shared host a single example can take longer with nothing wrong in the code. Explicit
``@settings(deadline=..., max_examples=...)`` in a test still wins.
"""

from hypothesis import settings

# 25 examples per property instead of Hypothesis's 100 where a test does not set its own (the
# codec properties do, and keep theirs): the x86_64 run does the full search; here the point is
# the architecture (byte order, float packing), which a few examples cover
settings.register_profile("arm64-emulated", deadline=None, max_examples=25)
settings.load_profile("arm64-emulated")
