"""The host side of the wire protocol (protocol/SPEC.md): packets, messages, HID reports, frames.

    constants  MsgType, ErrorCode, PixelFormat, Pattern, PROTOCOL_VERSION; update: InfoFlag, ImageState, key
    framing    encode_packet(), StreamDecoder -> Packet / FrameError events
    messages   one frozen dataclass per message; encode(), decode(), wire()
    hid        the stream in 64-byte HID reports
    frames     a frame of cells as FRAME_DATA + PRESENT and back (numpy; import it explicitly)
    errors     ProtocolError, the one error type, with an ErrorCode
"""
from .constants import PROTOCOL_VERSION, ErrorCode, ImageState, InfoFlag, MsgType, Pattern, PixelFormat
from .errors import ProtocolError
from .framing import Event, FrameError, Packet, StreamDecoder, encode_packet
from .hid import HidDecoder, to_reports
from .messages import MESSAGE_CLASSES, Message, Sector, decode, decode_packet, encode, wire

__all__ = [
    "PROTOCOL_VERSION", "MsgType", "ErrorCode", "PixelFormat", "Pattern", "InfoFlag", "ImageState", "ProtocolError",
    "Packet", "FrameError", "Event", "StreamDecoder", "encode_packet", "HidDecoder", "to_reports",
    "Message", "Sector", "MESSAGE_CLASSES", "encode", "decode", "decode_packet", "wire",
]
