/* RF frame codec for the robot firmware (C99, no dynamic memory).
 * Wire format: docs/rf-protocol.md (version 3, signed, with echo). Mirrors sharkswarm/comms/frame.py
 * (codec) and signing.py (the robot's receiver: replay window, freshness, host clock estimate); both
 * are tested against comms/firmware/rf_vectors.json. The MAC is HMAC-SHA256 (rf_sha256.c) truncated
 * to 48 bits. Times are 10 us ticks: host timestamps, and the robot's own clock passed as `now`. */
#ifndef RF_FRAME_H
#define RF_FRAME_H

#include <stddef.h>
#include <stdint.h>

#define RF_PROTOCOL_VERSION 3u
#define RF_UNSIGNED_VERSION 1u /* the unsigned protocol of before: rejected as RF_ERR_UNSIGNED (2: RF_ERR_VERSION) */
#define RF_BROADCAST_ID 0xFFu
#define RF_HOST_ID 0xF0u
#define RF_MAX_ROBOT_ID 0xEFu
#define RF_MAX_RAW_SIZE 48u
#define RF_MAX_WIRE_SIZE (RF_MAX_RAW_SIZE + 2u) /* COBS overhead + 0x00 delimiter */
#define RF_HEADER_SIZE 6u
#define RF_TIMESTAMP_SIZE 6u
#define RF_MAC_SIZE 6u
#define RF_SIGNATURE_SIZE (1u + 2u * RF_TIMESTAMP_SIZE + RF_MAC_SIZE) /* link id, timestamp, echo, MAC */
#define RF_CRC_SIZE 4u
#define RF_KEY_SIZE 32u
#define RF_MAX_TIMESTAMP 0xFFFFFFFFFFFFull
#define RF_MAX_LINKS 4u       /* link ids 0-3: one replay window and host clock estimate each */
#define RF_REPLAY_HISTORY 16u /* accepted timestamps remembered per link ("replay" vs "stale") */
#define RF_SENT_HISTORY 16u   /* telemetry timestamps remembered for the echoes of host frames */
#define RF_MAX_AGE 50000u     /* ticks (0.5 s) a host frame may be behind the host clock estimate */
#define RF_ECHO_WINDOW 25000u /* ticks (0.25 s): an echo of a telemetry sent this recently proves freshness */
#define RF_KEY_FILE_SIZE 74u

enum rf_type { RF_SET_CPG = 0x01, RF_STOP = 0x02, RF_HEARTBEAT = 0x03, RF_TELEMETRY = 0x81 };
enum rf_failsafe { RF_IDLE = 0, RF_ACTIVE = 1, RF_STOPPED = 2, RF_TRIPPED = 3 };

/* Results. Decode checks, in frame.py's order: length, cobs, length, crc, unsigned, version,
 * length, type, payload; the receiver then: sender, broadcast, mac, replay/stale, unsynced/late. */
enum rf_status {
    RF_OK = 0,
    RF_ERR_COBS = 1,
    RF_ERR_LENGTH = 2,
    RF_ERR_CRC = 3,
    RF_ERR_VERSION = 4,
    RF_ERR_TYPE = 5,
    RF_ERR_PAYLOAD = 6,
    RF_ERR_UNSIGNED = 7,
    RF_ERR_SENDER = 8,
    RF_ERR_BROADCAST = 9,
    RF_ERR_MAC = 10,
    RF_ERR_REPLAY = 11,
    RF_ERR_STALE = 12,
    RF_NOT_MINE = 13,   /* receiver: addressed to another robot (not an error, not counted) */
    RF_ERR_FIELD = 14,  /* encode: a field out of its wire range */
    RF_ERR_BUFFER = 15, /* encode: output buffer smaller than RF_MAX_WIRE_SIZE */
    RF_ERR_UNSYNCED = 16, /* no fresh echo and no host clock estimate on the link (after boot) */
    RF_ERR_LATE = 17,     /* no fresh echo and more than RF_MAX_AGE behind the host clock estimate */
    RF_N_STATUS = 18
};

typedef struct {
    uint8_t version, dst, src, type;
    uint16_t seq;
    /* SET_CPG and TELEMETRY */
    uint16_t omega_mhz;
    int16_t offset_mrad; /* -32768 is invalid */
    /* TELEMETRY only */
    uint16_t last_seq;
    uint8_t failsafe; /* 0-3 */
    uint16_t battery_mv;
    /* signature */
    uint8_t link_id;
    uint64_t timestamp; /* 48 bits */
    uint64_t echo;      /* 48 bits: the timestamp of the peer's frame this one answers (0: none) */
    uint8_t mac[RF_MAC_SIZE];
} rf_frame;

uint32_t rf_crc32(const uint8_t *data, size_t len);
/* The 48-bit MAC of `f` under `key`: HMAC-SHA256(key, header | payload | link id | timestamp | echo)[:6]. */
enum rf_status rf_mac(const rf_frame *f, const uint8_t key[RF_KEY_SIZE], uint8_t mac[RF_MAC_SIZE]);
/* Sign `f` with `key` and encode it into `out` (capacity `cap` >= RF_MAX_WIRE_SIZE), including the
 * trailing 0x00; *written gets the length. RF_ERR_FIELD if a field is out of range (version not 3,
 * unknown type, offset -32768, failsafe > 3, timestamp or echo > 48 bits), RF_ERR_BUFFER if cap is too small;
 * nothing is written then. */
enum rf_status rf_encode(const rf_frame *f, const uint8_t key[RF_KEY_SIZE], uint8_t *out, size_t cap,
                         size_t *written);
/* COBS: encode `n` < 254 bytes into `out` (n + 2 bytes, with the trailing 0x00), returns its length;
 * decode `len` bytes without the delimiter into `raw` (capacity >= len), *n its length, or RF_ERR_COBS. */
size_t rf_cobs_encode(const uint8_t *raw, size_t n, uint8_t *out);
enum rf_status rf_cobs_decode(const uint8_t *data, size_t len, uint8_t *raw, size_t *n);
/* Decode one frame's COBS bytes (without the delimiter). The MAC is returned in f->mac, unverified. */
enum rf_status rf_decode(const uint8_t *data, size_t len, rf_frame *f);

/* A robot's receiver: its keys, per host link a replay window and an estimate of the host clock,
 * the telemetry it sent lately (what host frames echo), rejections by status. RAM only: after a
 * boot the first frame accepted on a link is one echoing a telemetry sent since (docs/rf-protocol.md,
 * "Freshness"). */
typedef struct {
    uint8_t own_id, host_id;
    uint8_t key[RF_KEY_SIZE], broadcast_key[RF_KEY_SIZE];
    uint64_t last[RF_MAX_LINKS]; /* highest accepted timestamp */
    uint64_t recent[RF_MAX_LINKS][RF_REPLAY_HISTORY];
    uint8_t n_recent[RF_MAX_LINKS], next_recent[RF_MAX_LINKS];
    int64_t offset[RF_MAX_LINKS]; /* host clock - robot clock (ticks) where bit l of `synced` is set */
    uint8_t synced;
    uint64_t sent_timestamp[RF_SENT_HISTORY], sent_at[RF_SENT_HISTORY]; /* telemetry timestamp, robot clock */
    uint8_t n_sent, next_sent;
    uint32_t counts[RF_N_STATUS];
} rf_receiver;

void rf_receiver_init(rf_receiver *rx, uint8_t own_id, const uint8_t key[RF_KEY_SIZE],
                      const uint8_t broadcast_key[RF_KEY_SIZE]);
/* Decide on a decoded frame at robot clock `now`: RF_OK (act on it), RF_NOT_MINE, or the rejection
 * (counted). Answer an accepted, RF_ERR_UNSYNCED or RF_ERR_LATE unicast frame with a TELEMETRY echoing
 * its timestamp on its link, and pass that telemetry to rf_sent. */
enum rf_status rf_receive(rf_receiver *rx, const rf_frame *f, uint64_t now);
/* Record a TELEMETRY the robot sent at robot clock `now`, timestamp `timestamp` (its counter, never 0). */
void rf_sent(rf_receiver *rx, uint64_t timestamp, uint64_t now);
/* The host clock on `link` as estimated at robot clock `now` into *host: 1, or 0 before a sync. The
 * failsafe trips when it is the timeout past the last accepted SET_CPG's timestamp. */
int rf_host_clock(const rf_receiver *rx, uint8_t link, uint64_t now, uint64_t *host);
/* Parse a key file of `shark-runtime keys init`: robot id, its key and the broadcast key. */
enum rf_status rf_keys_load(const uint8_t *file, size_t len, uint8_t *robot_id, uint8_t key[RF_KEY_SIZE],
                            uint8_t broadcast_key[RF_KEY_SIZE]);

/* Stream decoder: feed received bytes one at a time. */
typedef struct {
    uint8_t buf[RF_MAX_WIRE_SIZE];
    size_t len;
    uint8_t overflow;
} rf_stream;

void rf_stream_init(rf_stream *s);
/* Returns RF_OK with *f filled when `byte` completes a frame that decodes; an rf_status error when
 * it completes a rejected chunk; -1 when no chunk ended. */
int rf_stream_feed(rf_stream *s, uint8_t byte, rf_frame *f);

#endif
