"""HOST[:PORT] as --view, --usbip and ports --usbip take it."""
import pytest

from latpanel.address import host_port


@pytest.mark.parametrize("text, want", [
    ("127.0.0.1", ("127.0.0.1", 3240)), ("10.0.0.2:0", ("10.0.0.2", 0)), (":5", ("127.0.0.1", 5)),
    ("pi.local:3241", ("pi.local", 3241)), ("[::1]:3240", ("::1", 3240)), ("[::1]", ("::1", 3240)),
    ("::1", ("::1", 3240)),  # a bare IPv6 address: its colons are not a port
])
def test_forms(text, want):
    assert host_port(text, 3240) == want


@pytest.mark.parametrize("text", ["host:70000", "host:-1", "host:x", "[::1", "[::1]x", "[::1]:y"])
def test_refused(text):
    with pytest.raises(ValueError):
        host_port(text, 3240)
