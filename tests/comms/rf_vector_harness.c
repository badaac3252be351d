/* Runs the C frame codec on commands from stdin, for tests/comms/test_firmware_codec.py:
 *   D <hex>                 decode one frame  -> "OK <13 fields> <mac hex>" or "ERR <status>"
 *   E <key hex> <13 fields> sign and encode   -> "<hex>" or "ERR <status>"
 *   S <hex>                 stream-decode     -> "F <13 fields>" / "R <status>" per chunk, then "END"
 *   H <key hex> <msg hex>   HMAC-SHA256       -> "<hex>"
 *   Q <msg hex> / A <n>     SHA-256 of the bytes / of n letters 'a' -> "<hex>"
 *   K <key file hex>        rf_keys_load      -> "OK <id> <key hex> <broadcast key hex>" or "ERR <status>"
 *   V <own id> <key file hex>  start a robot receiver with that key file (robot clock 0)
 *   T <ticks>               set the robot clock
 *   C <timestamp>           the robot sent a telemetry with that timestamp now (rf_sent)
 *   W <hex>                 stream-decode into the receiver -> one status per chunk ("-" none), then "END"
 *   G                       host clock estimates of links 0 and 1 -> "G <ticks or -> <ticks or ->" */
#include <ctype.h>
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rf_frame.h"
#include "rf_sha256.h"

static char line[1 << 16];
static uint8_t bytes[1 << 15];

static size_t unhex(const char *s, uint8_t *out)
{
    size_t n = 0;
    unsigned v;
    while (isxdigit((unsigned char)s[0]) && isxdigit((unsigned char)s[1]) && sscanf(s, "%2x", &v) == 1) {
        out[n++] = (uint8_t)v;
        s += 2;
    }
    return n;
}

static void print_hex(const uint8_t *p, size_t n)
{
    for (size_t i = 0; i < n; i++)
        printf("%02x", p[i]);
}

static void print_fields(const rf_frame *f)
{
    printf("%u %u %u %u %u %u %d %u %u %u %u %" PRIu64 " %" PRIu64, f->version, f->dst, f->src, f->seq, f->type,
           f->omega_mhz, f->offset_mrad, f->last_seq, f->failsafe, f->battery_mv, f->link_id, f->timestamp, f->echo);
}

static const char *parse_fields(const char *s, rf_frame *f)
{
    unsigned v[11];
    int off, used = 0;
    uint64_t ts, echo;
    sscanf(s, "%u %u %u %u %u %u %d %u %u %u %u %" SCNu64 " %" SCNu64 "%n", &v[0], &v[1], &v[2], &v[3], &v[4],
           &v[5], &off, &v[7], &v[8], &v[9], &v[10], &ts, &echo, &used);
    *f = (rf_frame){.version = (uint8_t)v[0], .dst = (uint8_t)v[1], .src = (uint8_t)v[2], .seq = (uint16_t)v[3],
                    .type = (uint8_t)v[4], .omega_mhz = (uint16_t)v[5], .offset_mrad = (int16_t)off,
                    .last_seq = (uint16_t)v[7], .failsafe = (uint8_t)v[8], .battery_mv = (uint16_t)v[9],
                    .link_id = (uint8_t)v[10], .timestamp = ts, .echo = echo};
    return s + used;
}

int main(void)
{
    rf_frame f;
    rf_receiver rx;
    uint64_t now = 0, host;
    uint8_t key[RF_KEY_SIZE], bkey[RF_KEY_SIZE], digest[RF_SHA256_SIZE];
    while (fgets(line, sizeof line, stdin)) {
        line[strcspn(line, "\r\n")] = 0;
        char cmd = line[0];
        const char *arg = line + 2;
        if (cmd == 'D') {
            size_t n = unhex(arg, bytes);
            if (n > 0 && bytes[n - 1] == 0)
                n--;
            enum rf_status st = rf_decode(bytes, n, &f);
            if (st == RF_OK) {
                printf("OK ");
                print_fields(&f);
                printf(" ");
                print_hex(f.mac, RF_MAC_SIZE);
                printf("\n");
            } else {
                printf("ERR %d\n", st);
            }
        } else if (cmd == 'E') {
            unhex(arg, key);
            parse_fields(arg + 2 * RF_KEY_SIZE + 1, &f);
            uint8_t out[RF_MAX_WIRE_SIZE];
            size_t n;
            enum rf_status st = rf_encode(&f, key, out, sizeof out, &n);
            if (st != RF_OK)
                printf("ERR %d", st);
            print_hex(out, n);
            printf("\n");
        } else if (cmd == 'S' || cmd == 'W') {
            size_t n = unhex(arg, bytes);
            rf_stream s;
            rf_stream_init(&s);
            for (size_t i = 0; i < n; i++) {
                int r = rf_stream_feed(&s, bytes[i], &f);
                if (r == RF_OK && cmd == 'S') {
                    printf("F ");
                    print_fields(&f);
                    printf("\n");
                } else if (r == RF_OK) {
                    printf("%d\n", rf_receive(&rx, &f, now));
                } else if (r > 0) {
                    printf("R %d\n", r);
                }
            }
            printf("END\n");
        } else if (cmd == 'H') {
            size_t kn = unhex(arg, bytes);
            const char *msg = strchr(arg, ' ') + 1;
            static uint8_t m[1 << 14];
            size_t mn = unhex(msg, m);
            rf_hmac_sha256(bytes, kn, m, mn, digest);
            print_hex(digest, RF_SHA256_SIZE);
            printf("\n");
        } else if (cmd == 'Q' || cmd == 'A') {
            rf_sha256 h;
            rf_sha256_init(&h);
            if (cmd == 'Q') {
                rf_sha256_update(&h, bytes, unhex(arg, bytes));
            } else {
                unsigned long n = strtoul(arg, NULL, 10);
                memset(bytes, 'a', 1000);
                for (unsigned long k = 0; k < n; k += 1000)
                    rf_sha256_update(&h, bytes, n - k < 1000 ? n - k : 1000);
            }
            rf_sha256_final(&h, digest);
            print_hex(digest, RF_SHA256_SIZE);
            printf("\n");
        } else if (cmd == 'K' || cmd == 'V') {
            const char *file = cmd == 'K' ? arg : strchr(arg, ' ') + 1;
            uint8_t id;
            enum rf_status st = rf_keys_load(bytes, unhex(file, bytes), &id, key, bkey);
            if (st != RF_OK) {
                printf("ERR %d\n", st);
            } else if (cmd == 'K') {
                printf("OK %u ", id);
                print_hex(key, RF_KEY_SIZE);
                printf(" ");
                print_hex(bkey, RF_KEY_SIZE);
                printf("\n");
            } else {
                rf_receiver_init(&rx, (uint8_t)strtoul(arg, NULL, 10), key, bkey);
                now = 0;
                printf("OK\n");
            }
        } else if (cmd == 'T') {
            now = strtoull(arg, NULL, 10);
        } else if (cmd == 'C') {
            rf_sent(&rx, strtoull(arg, NULL, 10), now);
        } else if (cmd == 'G') {
            printf("G");
            for (uint8_t l = 0; l < 2; l++) {
                if (rf_host_clock(&rx, l, now, &host))
                    printf(" %" PRIu64, host);
                else
                    printf(" -");
            }
            printf("\n");
        }
        fflush(stdout);
    }
    return 0;
}
