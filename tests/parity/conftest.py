"""Parity tests: a module sets ``NATIVE_REQUIRED = (available, "what")``; its tests then fail
with ``SPACEARM_NATIVE=on`` and no build, and are skipped (saying why) otherwise
(:func:`helpers.native.require`)."""

from __future__ import annotations

import pytest
from helpers.native import require


@pytest.fixture(autouse=True)
def _native_required(request):
    need = getattr(request.module, "NATIVE_REQUIRED", None)
    if need is not None:
        require(*need)
