/* RF frame codec for the robot firmware: CRC-32, COBS, frame encode/decode, stream decoder. */
#include "rf_frame.h"

#include <string.h>

uint32_t rf_crc32(const uint8_t *data, size_t len)
{
    /* CRC-32/ISO-HDLC (zlib's crc32), bitwise: small and table-free. */
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < len; i++) {
        crc ^= data[i];
        for (int k = 0; k < 8; k++)
            crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    }
    return ~crc;
}

static void put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }

static size_t payload_size(uint8_t type)
{
    switch (type) {
    case RF_SET_CPG: return 4;
    case RF_STOP: case RF_HEARTBEAT: return 0;
    case RF_TELEMETRY: return 9;
    default: return (size_t)-1;
    }
}

size_t rf_encode(const rf_frame *f, uint8_t *out, size_t cap)
{
    uint8_t raw[RF_MAX_RAW_SIZE];
    size_t n = payload_size(f->type);
    if (n == (size_t)-1 || cap < RF_MAX_WIRE_SIZE)
        return 0;
    raw[0] = f->version; raw[1] = f->dst; raw[2] = f->src;
    put_u16(raw + 3, f->seq);
    raw[5] = f->type;
    uint8_t *p = raw + RF_HEADER_SIZE;
    if (f->type == RF_SET_CPG || f->type == RF_TELEMETRY) {
        put_u16(p, f->omega_mhz);
        put_u16(p + 2, (uint16_t)f->offset_mrad);
    }
    if (f->type == RF_TELEMETRY) {
        put_u16(p + 4, f->last_seq);
        p[6] = f->failsafe;
        put_u16(p + 7, f->battery_mv);
    }
    n += RF_HEADER_SIZE;
    uint32_t crc = rf_crc32(raw, n);
    for (int k = 0; k < 4; k++)
        raw[n++] = (uint8_t)(crc >> (8 * k));
    /* COBS: raw is < 254 bytes, so every block ends at a zero or at the end. */
    size_t code_at = 0, o = 1;
    for (size_t i = 0; i < n; i++) {
        if (raw[i] == 0) {
            out[code_at] = (uint8_t)(o - code_at);
            code_at = o++;
        } else {
            out[o++] = raw[i];
        }
    }
    out[code_at] = (uint8_t)(o - code_at);
    out[o++] = 0;
    return o;
}

enum rf_status rf_decode(const uint8_t *data, size_t len, rf_frame *f)
{
    uint8_t raw[RF_MAX_WIRE_SIZE];
    size_t n = 0, i = 0;
    if (len == 0 || len > RF_MAX_WIRE_SIZE - 1)
        return RF_ERR_LENGTH;
    while (i < len) {
        uint8_t code = data[i];
        size_t end = i + code;
        if (code == 0 || end > len)
            return RF_ERR_COBS;
        for (size_t k = i + 1; k < end; k++) {
            if (data[k] == 0)
                return RF_ERR_COBS;
            raw[n++] = data[k];
        }
        i = end;
        if (i < len)
            raw[n++] = 0;
    }
    if (n < RF_HEADER_SIZE + RF_CRC_SIZE || n > RF_MAX_RAW_SIZE)
        return RF_ERR_LENGTH;
    size_t body = n - RF_CRC_SIZE;
    uint32_t crc = (uint32_t)raw[body] | ((uint32_t)raw[body + 1] << 8) | ((uint32_t)raw[body + 2] << 16) |
                   ((uint32_t)raw[body + 3] << 24);
    if (rf_crc32(raw, body) != crc)
        return RF_ERR_CRC;
    if (raw[0] != RF_PROTOCOL_VERSION)
        return RF_ERR_VERSION;
    size_t want = payload_size(raw[5]);
    if (want == (size_t)-1)
        return RF_ERR_TYPE;
    if (body - RF_HEADER_SIZE != want)
        return RF_ERR_PAYLOAD;
    memset(f, 0, sizeof *f);
    f->version = raw[0]; f->dst = raw[1]; f->src = raw[2];
    f->seq = get_u16(raw + 3);
    f->type = raw[5];
    const uint8_t *p = raw + RF_HEADER_SIZE;
    if (f->type == RF_SET_CPG || f->type == RF_TELEMETRY) {
        f->omega_mhz = get_u16(p);
        f->offset_mrad = (int16_t)get_u16(p + 2);
        if (f->offset_mrad == INT16_MIN)
            return RF_ERR_PAYLOAD;
    }
    if (f->type == RF_TELEMETRY) {
        f->last_seq = get_u16(p + 4);
        f->failsafe = p[6];
        f->battery_mv = get_u16(p + 7);
        if (f->failsafe > RF_TRIPPED)
            return RF_ERR_PAYLOAD;
    }
    return RF_OK;
}

void rf_stream_init(rf_stream *s)
{
    s->len = 0;
    s->overflow = 0;
}

int rf_stream_feed(rf_stream *s, uint8_t byte, rf_frame *f)
{
    if (byte != 0) {
        if (s->overflow)
            return -1;
        if (s->len == RF_MAX_WIRE_SIZE - 1) {
            s->overflow = 1;
            s->len = 0;
            return -1;
        }
        s->buf[s->len++] = byte;
        return -1;
    }
    int result = -1;
    if (s->overflow)
        result = RF_ERR_LENGTH;
    else if (s->len > 0)
        result = rf_decode(s->buf, s->len, f);
    rf_stream_init(s);
    return result;
}
