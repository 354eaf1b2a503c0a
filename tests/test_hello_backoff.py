"""protocol.hello_backoff: HELLO at once, again after the first wait, then twice as long each time
up to the longest wait (times worked out by hand, in whole units so that no rounding enters)."""
from latpanel.protocol.hello_backoff import HELLO_RETRY_FIRST_S, HelloBackoff


def test_hello_is_due_at_once_then_after_doubling_waits_up_to_the_longest():
    b = HelloBackoff(most_s=4, first_s=1)
    due = [t for t in range(20) if b.due(t)]
    assert due == [0, 1, 3, 7, 11, 15, 19]  # waits 1, 2, 4, then 4 each


def test_the_first_wait_is_25_ms():
    b = HelloBackoff(most_s=0.25)
    assert b.due(10.0) and not b.due(10.0 + HELLO_RETRY_FIRST_S / 2) and b.due(10.0 + HELLO_RETRY_FIRST_S)
    assert HELLO_RETRY_FIRST_S == 0.025
