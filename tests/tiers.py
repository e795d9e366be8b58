"""Which tier is running, and how hard a property test searches in it.

``make test-fast`` sets ``QUAD_TEST_TIER=fast``: the tier you run while you work, under a
minute. Property tests search with a fifth of their examples there (at least 20); the full
suite (``make test``, CI) runs every example. The properties and strategies are the same in
both tiers: only the search is shorter.
"""

from __future__ import annotations

import os

FAST_TIER = os.environ.get("QUAD_TEST_TIER") == "fast"


def examples(full: int) -> int:
    """Hypothesis ``max_examples`` for a test that searches ``full`` examples in the suite."""
    return max(20, full // 5) if FAST_TIER else full
