"""`latpanel info` refuses what is not a panel: one line, exit 1 for link failures, 2 for bad input."""
import os

from latpanel.cli import main


def run(capsys, *argv):
    status = main(["info", *argv])
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("latpanel: error:"), err
    return status, err


def test_missing_port_is_a_runtime_failure(capsys):
    status, err = run(capsys, "--port", "/dev/no-such-port")
    assert status == 1 and "/dev/no-such-port" in err


def test_a_looped_back_link_is_recognised(capsys):
    status, err = run(capsys, "--port", "loop://", "--timeout", "1")
    assert status == 1 and "looped back" in err


def test_silence_times_out(capsys):
    master, slave = os.openpty()
    try:
        status, err = run(capsys, "--port", os.ttyname(slave), "--timeout", "1")
    finally:
        os.close(master)
        os.close(slave)
    assert status == 1 and "1" in err


def test_bad_arguments_exit_2(capsys):
    status, _ = run(capsys, "--port", "loop://", "--timeout", "-3")
    assert status == 2
