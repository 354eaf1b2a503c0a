"""Streaming pictures to a panel: `latpanel stream` and `latpanel ports`.

    sources    where frames come from: image and video files, cameras, image sequences, raw RGB on
               stdin, test patterns (images in RGB, or cells for cell-space patterns)
    transport  one byte-stream interface over serial ports / pyserial URLs (sim://), USB HID
               (64-byte reports, SPEC section 6) and USB bulk (pyusb)
    discovery  serial ports and HID devices, probed with HELLO; --port auto
    session    handshake, layout check, credits (SPEC section 4), newest frame wins, keep-alive,
               reconnect, latency and NAK counts

Submodules are imported explicitly; importing the package loads nothing heavy.
"""
