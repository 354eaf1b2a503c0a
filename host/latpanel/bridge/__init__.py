"""`latpanel bridge` (issue 16): the lighting protocols that existing software speaks (E1.31/sACN,
Art-Net, DDP, Open Pixel Control, TPM2, Adalight), decoded into frames for the panel.

This package's protocol modules are pure decoders and encoders, one per protocol, with no sockets:
each takes the bytes of one datagram (or a stream's bytes, incrementally) and returns what they
say, or raises PacketError naming why the packet is dropped. The bridge (sockets, sources,
universes, sync, the session) is built on them.
"""
