"""How the tests wait: for a condition, never for a stretch of wall-clock time.

A test that waits on something (a browser, a server, a subprocess, a cluster)
polls for the condition it needs, with one generous cap, :data:`CAP`, that
only a hung process reaches: on a busy machine a test takes longer, it does
not fail.  No test asserts on wall-clock time; where a test needs time to
pass (the replay's playback), it drives the clock itself
(tests/test_browser.py).  scripts/check_under_load.py runs the suite with
every core busy (docs/testing.md).
"""

from __future__ import annotations

import select
import time
from collections.abc import Callable
from typing import IO, TypeVar

import pytest

T = TypeVar("T")

#: The cap of every wait [s]: a bound for a hung process, never a budget for a slow one.
CAP = 600.0


def until(condition: Callable[[], T], what: str, cap: float = CAP, poll: float = 0.05) -> T:
    """Poll ``condition`` until it returns a true value, and return that value.

    Args:
        condition: What to wait for; called every ``poll`` seconds.
        what: What it is, in words, for the failure message.
        cap: Give up after this long [s].
        poll: Pause between calls [s].

    Raises:
        pytest.fail.Exception: ``condition`` stayed false for ``cap`` seconds;
            the message says what the test was waiting for.
    """
    deadline = time.monotonic() + cap
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"gave up after {cap:.0f} s waiting for {what}", pytrace=False)
        time.sleep(poll)


def line_of(stream: IO[str], what: str, cap: float = CAP) -> str:
    """The next line of a subprocess's text pipe, waited for at most ``cap`` seconds.

    Raises:
        pytest.fail.Exception: No line came (the process hung, or closed the pipe).
    """
    if not select.select([stream], [], [], cap)[0]:
        pytest.fail(f"gave up after {cap:.0f} s waiting for {what}", pytrace=False)
    line = stream.readline()
    if not line:
        pytest.fail(f"the process closed its output before {what}", pytrace=False)
    return line
