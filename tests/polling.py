"""Waiting on an observable condition in the process tests (never a blind sleep)."""

import time


def wait_for(pred, timeout_s: float, what: str, poll_s: float = 0.05) -> None:
    """Poll `pred` until it holds; AssertionError naming `what` after timeout_s."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(poll_s)
    raise AssertionError(f"timed out waiting for {what}")
