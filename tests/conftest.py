"""Suite-wide fixtures."""

from __future__ import annotations

import signal

import pytest


@pytest.fixture(autouse=True)
def _python_sigint_handler():
    """Run each test with Python's own SIGINT handler. A suite started as a background job
    inherits SIGINT ignored (POSIX shells do that for ``cmd &``, and CI runners may), and the
    Ctrl-C tests are about what a real Ctrl-C does in a terminal."""
    before = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, before)


def _hypothesis_profiles() -> None:
    """Fuzz tests run the same examples on every run (``derandomize``), so the default suite
    and CI never fail by chance; ``HYPOTHESIS_PROFILE=explore`` draws new examples each run
    for a longer hunt."""
    import os

    from hypothesis import settings

    settings.register_profile("default-suite", derandomize=True, deadline=None)
    settings.register_profile("explore", derandomize=False, deadline=None)
    settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default-suite"))


_hypothesis_profiles()
