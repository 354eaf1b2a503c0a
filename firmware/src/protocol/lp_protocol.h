/* latpanel wire protocol, version 1: the numbers both ends must agree on.
 *
 * Hand-written from protocol/vectors/generate.py (the spec as code); the ctest `constants` test
 * checks every value here against protocol/vectors/constants.json, so a spec change that is not
 * carried over fails the build's tests instead of drifting silently. */
#ifndef LP_PROTOCOL_H
#define LP_PROTOCOL_H

#define LP_PROTOCOL_VERSION 1

/* Packet = header (type u8, seq u16 LE) + payload + CRC-32 (LE) over header and payload. */
#define LP_HEADER_SIZE 3
#define LP_CRC_SIZE 4
#define LP_MIN_PACKET (LP_HEADER_SIZE + LP_CRC_SIZE)
/* The decoded packet size for a given largest payload: what a decoder's storage must hold. */
#define LP_MAX_PACKET(max_payload) ((max_payload) + LP_MIN_PACKET)

/* Message types. Host-to-device types are < 0x80, device-to-host types have bit 7 set. */
typedef enum {
    LP_TYPE_HELLO = 0x01,
    LP_TYPE_PING = 0x02,
    LP_TYPE_GET_STATS = 0x03,
    LP_TYPE_FRAME_DATA = 0x10,
    LP_TYPE_PRESENT = 0x11,
    LP_TYPE_SET_BRIGHTNESS = 0x20,
    LP_TYPE_SET_LUT = 0x21,
    LP_TYPE_SET_POWER_LIMIT = 0x22,
    LP_TYPE_SET_BLANK_TIMEOUT = 0x23,
    LP_TYPE_SET_SCAN = 0x24,
    LP_TYPE_TEST_PATTERN = 0x25,
    LP_TYPE_INFO = 0x81,
    LP_TYPE_PONG = 0x82,
    LP_TYPE_STATS = 0x83,
    LP_TYPE_ACK = 0x90,
    LP_TYPE_NAK = 0x91,
    LP_TYPE_CREDIT = 0x92
} lp_type;

/* Types reserved for firmware update (not defined in version 1; the codec treats them as unknown). */
#define LP_RESERVED_UPDATE_HOST_FIRST 0x30
#define LP_RESERVED_UPDATE_HOST_LAST 0x3F
#define LP_RESERVED_UPDATE_DEVICE_FIRST 0xB0
#define LP_RESERVED_UPDATE_DEVICE_LAST 0xBF

/* Error codes: carried in NAK.error, and returned by the codec (0 = no error). */
typedef enum {
    LP_OK = 0,
    LP_ERR_BAD_CRC = 1,
    LP_ERR_FRAMING = 2,
    LP_ERR_OVERSIZE = 3,
    LP_ERR_SHORT = 4,
    LP_ERR_UNKNOWN_TYPE = 5,
    LP_ERR_BAD_LENGTH = 6,
    LP_ERR_BAD_VALUE = 7,
    LP_ERR_UNSUPPORTED_FORMAT = 8,
    LP_ERR_BAD_OFFSET = 9,
    LP_ERR_NOT_READY = 10,
    LP_ERR_FRAME_INCOMPLETE = 11,
    LP_ERR_FRAME_CRC = 12,
    LP_ERR_BAD_VERSION = 13
} lp_error;

/* FRAME_DATA.format values. */
typedef enum {
    LP_PIXEL_RGB888 = 1,
    LP_PIXEL_RGB565 = 2
} lp_pixel_format;

/* TEST_PATTERN.pattern values. */
typedef enum {
    LP_PATTERN_OFF = 0,
    LP_PATTERN_SOLID = 1,
    LP_PATTERN_WALK = 2,
    LP_PATTERN_SCAN_LINES = 3,
    LP_PATTERN_MODULES = 4,
    LP_PATTERN_INDEX_GRADIENT = 5
} lp_pattern;

#endif /* LP_PROTOCOL_H */
