/* libFuzzer harness for the C codec (docs/rf-protocol.md, "Fuzzing"); build and run with
 *   python benchmarks/fuzz_rf.py --libfuzzer 60      (clang, ASan + UBSan, 60 s)
 * Input byte 0 picks the test:
 *   even: the rest is a received byte stream: stream decoder + robot receiver must not crash or
 *         misbehave (ASan/UBSan watch), whatever the bytes;
 *   odd:  the rest describes a valid signed frame and edits of its body; the CRC is recomputed
 *         after the edits, so only the MAC (or a structural check) can reject it. The frame echoes
 *         the receiver's one telemetry (so that, unchanged, it is fresh). A changed frame that the
 *         receiver accepts aborts the run (a false accept). */
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "rf_frame.h"

static const uint8_t KEY[RF_KEY_SIZE] = "sharkswarm fuzz key, robot 0 ..";
static const uint8_t BKEY[RF_KEY_SIZE] = "sharkswarm fuzz broadcast key .";
static const uint64_t CHALLENGE = 1; /* the timestamp of the telemetry the receiver sent at boot */

static int feed(const uint8_t *data, size_t n, rf_receiver *rx)
{
    rf_stream s;
    rf_frame f;
    int accepted = 0;
    rf_stream_init(&s);
    for (size_t i = 0; i < n; i++)
        if (rf_stream_feed(&s, data[i], &f) == RF_OK && rf_receive(rx, &f, 0) == RF_OK)
            accepted++;
    return accepted;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    rf_receiver rx;
    rf_receiver_init(&rx, 0, KEY, BKEY);
    rf_sent(&rx, CHALLENGE, 0);
    if (size < 1)
        return 0;
    if ((data[0] & 1) == 0) {
        feed(data + 1, size - 1, &rx);
        return 0;
    }
    if (size < 12)
        return 0;
    static const uint8_t types[4] = {RF_SET_CPG, RF_STOP, RF_HEARTBEAT, RF_STOP};
    rf_frame f = {.version = RF_PROTOCOL_VERSION, .dst = (data[1] & 3) == 3 ? RF_BROADCAST_ID : 0,
                  .src = RF_HOST_ID, .type = types[data[1] & 3], .seq = (uint16_t)(data[2] | data[3] << 8),
                  .omega_mhz = (uint16_t)(data[4] | data[5] << 8), .link_id = (uint8_t)(data[1] >> 2 & 3),
                  .echo = CHALLENGE};
    f.offset_mrad = (int16_t)(data[6] | data[7] << 8);
    if (f.offset_mrad == INT16_MIN)
        f.offset_mrad = 0;
    for (int k = 0; k < 4; k++)
        f.timestamp |= (uint64_t)data[8 + k] << (8 * k);
    f.timestamp += 1;
    uint8_t wire[RF_MAX_WIRE_SIZE], raw[RF_MAX_WIRE_SIZE + 64], orig[RF_MAX_WIRE_SIZE], out[2 * RF_MAX_WIRE_SIZE + 64];
    size_t n;
    if (rf_encode(&f, f.dst == RF_BROADCAST_ID ? BKEY : KEY, wire, sizeof wire, &n) != RF_OK)
        abort(); /* a valid frame must encode */
    size_t body;
    if (rf_cobs_decode(wire, n - 1, raw, &body) != RF_OK)
        abort();
    body -= RF_CRC_SIZE;
    memcpy(orig, raw, body);
    size_t orig_body = body;
    /* edits: (op, position, value) triples */
    for (size_t i = 12; i + 2 < size && i < 12 + 3 * 8; i += 3) {
        size_t pos = body ? data[i + 1] % body : 0;
        switch (data[i] % 4) {
        case 0: raw[pos] ^= data[i + 2] ? data[i + 2] : 1; break; /* change a byte */
        case 1: if (body + 1 < sizeof raw - RF_CRC_SIZE) { memmove(raw + pos + 1, raw + pos, body - pos); raw[pos] = data[i + 2]; body++; } break;
        case 2: if (body) { memmove(raw + pos, raw + pos + 1, body - pos - 1); body--; } break;
        default: body = pos; break; /* truncate */
        }
    }
    uint32_t crc = rf_crc32(raw, body);
    for (int k = 0; k < 4; k++)
        raw[body + k] = (uint8_t)(crc >> (8 * k));
    size_t m = rf_cobs_encode(raw, body + RF_CRC_SIZE, out);
    int changed = body != orig_body || memcmp(raw, orig, body) != 0;
    if (feed(out, m, &rx) && changed)
        abort(); /* a false accept */
    return 0;
}
