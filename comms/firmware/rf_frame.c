/* RF frame codec for the robot firmware: CRC-32, COBS, signed frame encode/decode, the robot's
 * receiver (keys, replay window, freshness, host clock estimate), key files, stream decoder. */
#include "rf_frame.h"

#include <string.h>

#include "rf_sha256.h"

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
static uint32_t get_u32(const uint8_t *p) { return get_u16(p) | ((uint32_t)get_u16(p + 2) << 16); }

static size_t payload_size(uint8_t type)
{
    switch (type) {
    case RF_SET_CPG: return 4;
    case RF_STOP: case RF_HEARTBEAT: return 0;
    case RF_TELEMETRY: return 9;
    default: return (size_t)-1;
    }
}

static void put_u48(uint8_t *p, uint64_t v)
{
    for (unsigned k = 0; k < RF_TIMESTAMP_SIZE; k++)
        p[k] = (uint8_t)(v >> (8 * k));
}

static uint64_t get_u48(const uint8_t *p)
{
    uint64_t v = 0;
    for (unsigned k = 0; k < RF_TIMESTAMP_SIZE; k++)
        v |= (uint64_t)p[k] << (8 * k);
    return v;
}

/* header | payload | link id | timestamp | echo into `raw`: the bytes the MAC covers. 0 if a field is invalid. */
static size_t signed_bytes(const rf_frame *f, uint8_t raw[RF_MAX_RAW_SIZE])
{
    size_t n = payload_size(f->type);
    if (n == (size_t)-1 || f->version != RF_PROTOCOL_VERSION || f->timestamp > RF_MAX_TIMESTAMP ||
        f->echo > RF_MAX_TIMESTAMP)
        return 0;
    if ((f->type == RF_SET_CPG || f->type == RF_TELEMETRY) && f->offset_mrad == INT16_MIN)
        return 0;
    if (f->type == RF_TELEMETRY && f->failsafe > RF_TRIPPED)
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
    raw[n++] = f->link_id;
    put_u48(raw + n, f->timestamp);
    put_u48(raw + n + RF_TIMESTAMP_SIZE, f->echo);
    return n + 2 * RF_TIMESTAMP_SIZE;
}

enum rf_status rf_mac(const rf_frame *f, const uint8_t key[RF_KEY_SIZE], uint8_t mac[RF_MAC_SIZE])
{
    uint8_t raw[RF_MAX_RAW_SIZE], full[RF_SHA256_SIZE];
    size_t n = signed_bytes(f, raw);
    if (n == 0)
        return RF_ERR_FIELD;
    rf_hmac_sha256(key, RF_KEY_SIZE, raw, n, full);
    memcpy(mac, full, RF_MAC_SIZE);
    return RF_OK;
}

enum rf_status rf_encode(const rf_frame *f, const uint8_t key[RF_KEY_SIZE], uint8_t *out, size_t cap,
                         size_t *written)
{
    uint8_t raw[RF_MAX_RAW_SIZE];
    *written = 0;
    if (cap < RF_MAX_WIRE_SIZE)
        return RF_ERR_BUFFER;
    size_t n = signed_bytes(f, raw);
    if (n == 0)
        return RF_ERR_FIELD;
    uint8_t full[RF_SHA256_SIZE];
    rf_hmac_sha256(key, RF_KEY_SIZE, raw, n, full);
    memcpy(raw + n, full, RF_MAC_SIZE);
    n += RF_MAC_SIZE;
    uint32_t crc = rf_crc32(raw, n);
    for (int k = 0; k < 4; k++)
        raw[n++] = (uint8_t)(crc >> (8 * k));
    *written = rf_cobs_encode(raw, n, out);
    return RF_OK;
}

size_t rf_cobs_encode(const uint8_t *raw, size_t n, uint8_t *out)
{
    /* n < 254, so every block ends at a zero or at the end. */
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

enum rf_status rf_cobs_decode(const uint8_t *data, size_t len, uint8_t *raw, size_t *n)
{
    size_t i = 0;
    *n = 0;
    while (i < len) {
        uint8_t code = data[i];
        size_t end = i + code;
        if (code == 0 || end > len)
            return RF_ERR_COBS;
        for (size_t k = i + 1; k < end; k++) {
            if (data[k] == 0)
                return RF_ERR_COBS;
            raw[(*n)++] = data[k];
        }
        i = end;
        if (i < len)
            raw[(*n)++] = 0;
    }
    return RF_OK;
}

enum rf_status rf_decode(const uint8_t *data, size_t len, rf_frame *f)
{
    uint8_t raw[RF_MAX_WIRE_SIZE];
    size_t n;
    if (len == 0 || len > RF_MAX_WIRE_SIZE - 1)
        return RF_ERR_LENGTH;
    if (rf_cobs_decode(data, len, raw, &n) != RF_OK)
        return RF_ERR_COBS;
    if (n < RF_HEADER_SIZE + RF_CRC_SIZE || n > RF_MAX_RAW_SIZE)
        return RF_ERR_LENGTH;
    size_t body = n - RF_CRC_SIZE;
    if (rf_crc32(raw, body) != get_u32(raw + body))
        return RF_ERR_CRC;
    if (raw[0] == RF_UNSIGNED_VERSION)
        return RF_ERR_UNSIGNED;
    if (raw[0] != RF_PROTOCOL_VERSION)
        return RF_ERR_VERSION;
    if (body < RF_HEADER_SIZE + RF_SIGNATURE_SIZE)
        return RF_ERR_LENGTH;
    size_t want = payload_size(raw[5]);
    if (want == (size_t)-1)
        return RF_ERR_TYPE;
    if (body - RF_HEADER_SIZE - RF_SIGNATURE_SIZE != want)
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
    const uint8_t *sig = p + want;
    f->link_id = sig[0];
    f->timestamp = get_u48(sig + 1);
    f->echo = get_u48(sig + 1 + RF_TIMESTAMP_SIZE);
    memcpy(f->mac, sig + 1 + 2 * RF_TIMESTAMP_SIZE, RF_MAC_SIZE);
    return RF_OK;
}

/* ---- the robot's receiver ---------------------------------------------------------------- */
void rf_receiver_init(rf_receiver *rx, uint8_t own_id, const uint8_t key[RF_KEY_SIZE],
                      const uint8_t broadcast_key[RF_KEY_SIZE])
{
    memset(rx, 0, sizeof *rx);
    rx->own_id = own_id;
    rx->host_id = RF_HOST_ID;
    memcpy(rx->key, key, RF_KEY_SIZE);
    memcpy(rx->broadcast_key, broadcast_key, RF_KEY_SIZE);
}

void rf_sent(rf_receiver *rx, uint64_t timestamp, uint64_t now)
{
    rx->sent_timestamp[rx->next_sent] = timestamp;
    rx->sent_at[rx->next_sent] = now;
    rx->next_sent = (uint8_t)((rx->next_sent + 1) % RF_SENT_HISTORY);
    if (rx->n_sent < RF_SENT_HISTORY)
        rx->n_sent++;
}

int rf_host_clock(const rf_receiver *rx, uint8_t link, uint64_t now, uint64_t *host)
{
    if (link >= RF_MAX_LINKS || !(rx->synced & (1u << link)))
        return 0;
    *host = (uint64_t)((int64_t)now + rx->offset[link]);
    return 1;
}

static int mac_equal(const uint8_t *a, const uint8_t *b)
{
    uint8_t diff = 0; /* constant time */
    for (unsigned i = 0; i < RF_MAC_SIZE; i++)
        diff |= (uint8_t)(a[i] ^ b[i]);
    return diff == 0;
}

/* Whether `f` echoes a telemetry the robot sent at most RF_ECHO_WINDOW before `now`. */
static int echo_fresh(const rf_receiver *rx, const rf_frame *f, uint64_t now)
{
    for (unsigned k = 0; k < rx->n_sent; k++)
        if (rx->sent_timestamp[k] == f->echo)
            return rx->sent_at[k] <= now && now - rx->sent_at[k] <= RF_ECHO_WINDOW;
    return 0;
}

static enum rf_status judge(rf_receiver *rx, const rf_frame *f, uint64_t now)
{
    int broadcast = f->dst == RF_BROADCAST_ID;
    if (f->dst != rx->own_id && !broadcast)
        return RF_NOT_MINE;
    if (f->link_id >= RF_MAX_LINKS || f->src != rx->host_id || f->type == RF_TELEMETRY)
        return RF_ERR_SENDER;
    if (broadcast && f->type != RF_STOP)
        return RF_ERR_BROADCAST;
    uint8_t mac[RF_MAC_SIZE];
    if (rf_mac(f, broadcast ? rx->broadcast_key : rx->key, mac) != RF_OK || !mac_equal(mac, f->mac))
        return RF_ERR_MAC;
    unsigned l = f->link_id;
    if (rx->n_recent[l] > 0 && f->timestamp <= rx->last[l]) {
        for (unsigned k = 0; k < rx->n_recent[l]; k++)
            if (rx->recent[l][k] == f->timestamp)
                return RF_ERR_REPLAY;
        return RF_ERR_STALE;
    }
    if (echo_fresh(rx, f, now))
        return RF_OK;
    uint64_t host;
    if (!rf_host_clock(rx, (uint8_t)l, now, &host))
        return RF_ERR_UNSYNCED;
    return (int64_t)(host - f->timestamp) > (int64_t)RF_MAX_AGE ? RF_ERR_LATE : RF_OK;
}

enum rf_status rf_receive(rf_receiver *rx, const rf_frame *f, uint64_t now)
{
    enum rf_status st = judge(rx, f, now);
    if (st != RF_OK) {
        if (st != RF_NOT_MINE)
            rx->counts[st]++;
        return st;
    }
    unsigned l = f->link_id;
    int64_t offset = (int64_t)f->timestamp - (int64_t)now;
    if (!echo_fresh(rx, f, now) && offset < rx->offset[l]) /* the age rule only ever raises the estimate */
        offset = rx->offset[l];
    rx->offset[l] = offset;
    rx->synced |= (uint8_t)(1u << l);
    rx->last[l] = f->timestamp;
    rx->recent[l][rx->next_recent[l]] = f->timestamp;
    rx->next_recent[l] = (uint8_t)((rx->next_recent[l] + 1) % RF_REPLAY_HISTORY);
    if (rx->n_recent[l] < RF_REPLAY_HISTORY)
        rx->n_recent[l]++;
    rx->counts[RF_OK]++;
    return RF_OK;
}

enum rf_status rf_keys_load(const uint8_t *file, size_t len, uint8_t *robot_id, uint8_t key[RF_KEY_SIZE],
                            uint8_t broadcast_key[RF_KEY_SIZE])
{
    /* "SKEY" | format 1 | robot id | robot key (32) | broadcast key (32) | CRC-32 LE of the 70 bytes before */
    if (len != RF_KEY_FILE_SIZE)
        return RF_ERR_LENGTH;
    if (rf_crc32(file, RF_KEY_FILE_SIZE - 4) != get_u32(file + RF_KEY_FILE_SIZE - 4))
        return RF_ERR_CRC;
    if (memcmp(file, "SKEY", 4) != 0 || file[4] != 1 || file[5] > RF_MAX_ROBOT_ID)
        return RF_ERR_VERSION;
    *robot_id = file[5];
    memcpy(key, file + 6, RF_KEY_SIZE);
    memcpy(broadcast_key, file + 6 + RF_KEY_SIZE, RF_KEY_SIZE);
    return RF_OK;
}

/* ---- stream decoder ------------------------------------------------------------------------ */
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
