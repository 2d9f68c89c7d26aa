"""How the parity tests treat a missing native build: by the switch ``SPACEARM_NATIVE``.

``on``: the build is required, so a missing twin FAILS the test (the loader raises already on
import; this covers what it cannot see). ``off``: there is nothing to compare with, the test
is skipped saying so. ``auto``: a missing build is skipped with its reason (a developer
machine without a compiler); CI runs with ``on``.
"""

from __future__ import annotations

import pytest

from spacearm.native import loader


def require(available: bool, what: str) -> None:
    """Call at the top of a parity test whose native twin is ``what``."""
    if available:
        return
    if loader.MODE == "on":
        pytest.fail(f"SPACEARM_NATIVE=on but {what} is not available: "
                    f"{loader.status()['missing']}")
    if loader.MODE == "off":
        pytest.skip(f"SPACEARM_NATIVE=off: no {what} to compare with")
    pytest.skip(f"{what} not built (SPACEARM_NATIVE=auto): {loader.status()['missing']}")
