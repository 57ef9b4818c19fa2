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
