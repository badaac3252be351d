/* RF frame codec for the robot firmware (C99, no dynamic memory).
 * Wire format: docs/rf-protocol.md. Mirrors sharkswarm/comms/frame.py; both are tested
 * against comms/firmware/rf_vectors.json. */
#ifndef RF_FRAME_H
#define RF_FRAME_H

#include <stddef.h>
#include <stdint.h>

#define RF_PROTOCOL_VERSION 1u
#define RF_BROADCAST_ID 0xFFu
#define RF_HOST_ID 0xF0u
#define RF_MAX_RAW_SIZE 32u
#define RF_MAX_WIRE_SIZE (RF_MAX_RAW_SIZE + 2u) /* COBS overhead + 0x00 delimiter */
#define RF_HEADER_SIZE 6u
#define RF_CRC_SIZE 4u

enum rf_type { RF_SET_CPG = 0x01, RF_STOP = 0x02, RF_HEARTBEAT = 0x03, RF_TELEMETRY = 0x81 };
enum rf_failsafe { RF_IDLE = 0, RF_ACTIVE = 1, RF_STOPPED = 2, RF_TRIPPED = 3 };

/* Decode results; the order of the checks (and so which error a bad frame gets) matches
 * frame.py: length, cobs, length, crc, version, type, payload. */
enum rf_status {
    RF_OK = 0,
    RF_ERR_COBS = 1,
    RF_ERR_LENGTH = 2,
    RF_ERR_CRC = 3,
    RF_ERR_VERSION = 4,
    RF_ERR_TYPE = 5,
    RF_ERR_PAYLOAD = 6
};

typedef struct {
    uint8_t version, dst, src, type;
    uint16_t seq;
    /* SET_CPG and TELEMETRY */
    uint16_t omega_mhz;
    int16_t offset_mrad;
    /* TELEMETRY only */
    uint16_t last_seq;
    uint8_t failsafe;
    uint16_t battery_mv;
} rf_frame;

uint32_t rf_crc32(const uint8_t *data, size_t len);
/* Encode `f` into `out` (capacity `cap`, RF_MAX_WIRE_SIZE is always enough), including the
 * trailing 0x00. Returns the number of bytes written, 0 if the type is unknown or cap too small. */
size_t rf_encode(const rf_frame *f, uint8_t *out, size_t cap);
/* Decode one frame's COBS bytes (without the delimiter). */
enum rf_status rf_decode(const uint8_t *data, size_t len, rf_frame *f);

/* Stream decoder: feed received bytes one at a time. */
typedef struct {
    uint8_t buf[RF_MAX_WIRE_SIZE];
    size_t len;
    uint8_t overflow;
} rf_stream;

void rf_stream_init(rf_stream *s);
/* Returns RF_OK with *f filled when `byte` completes a valid frame; an rf_status error when
 * it completes a rejected chunk; -1 when no chunk ended. */
int rf_stream_feed(rf_stream *s, uint8_t byte, rf_frame *f);

#endif
