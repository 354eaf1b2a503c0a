"""The progress bar stays silent for quick work and draws for long work."""
import io

from latpanel.progress import Progress


def test_quick_work_draws_nothing():
    out = io.StringIO()
    with Progress("x", delay=3600, stream=out, force=True) as p:
        p(5, 10)
        p(10, 10)
    assert out.getvalue() == ""


def test_long_work_draws_a_bar_and_ends_the_line():
    out = io.StringIO()
    with Progress("search", delay=0, stream=out, force=True) as p:
        p(10, 10)
    text = out.getvalue()
    assert "search [" in text and "100.0%" in text and text.endswith("\n")


def test_not_a_terminal_draws_nothing_unless_forced():
    out = io.StringIO()
    with Progress("x", delay=0, stream=out) as p:
        p(10, 10)
    assert out.getvalue() == ""
