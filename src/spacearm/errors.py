"""Errors raised at the user's edge: the CLI turns them into one line on stderr and exit 2."""


class InputError(ValueError):
    """Bad user input (file, scenario key, value). ``str(e)`` is the one line shown to the user."""


class RunFailure(RuntimeError):
    """A run that cannot go on (blow-up, NaN). Carries the reason; the log so far is kept."""


class NativeUnavailable(ImportError):
    """``SPACEARM_NATIVE=on`` and a compiled module is missing or unusable, or the switch has
    an unknown value (see :mod:`spacearm.native.loader`). Shown as one line, exit status 2."""
