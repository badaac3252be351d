/* Runs the C frame codec on commands from stdin, for tests/comms/test_firmware_codec.py:
 *   D <hex>        decode one frame  -> "OK <10 fields>" or "ERR <status>"
 *   E <10 fields>  encode one frame  -> "<hex>"
 *   S <hex>        stream-decode     -> "F <10 fields>" / "R <status>" per chunk, then "END" */
#include <stdio.h>
#include <string.h>

#include "rf_frame.h"

static char line[8192];
static uint8_t bytes[4096];

static size_t unhex(const char *s, uint8_t *out)
{
    size_t n = 0;
    unsigned v;
    while (sscanf(s, "%2x", &v) == 1) {
        out[n++] = (uint8_t)v;
        s += 2;
    }
    return n;
}

static void print_fields(const rf_frame *f)
{
    printf("%u %u %u %u %u %u %d %u %u %u\n", f->version, f->dst, f->src, f->seq, f->type, f->omega_mhz,
           f->offset_mrad, f->last_seq, f->failsafe, f->battery_mv);
}

int main(void)
{
    rf_frame f;
    while (fgets(line, sizeof line, stdin)) {
        line[strcspn(line, "\r\n")] = 0;
        if (line[0] == 'D') {
            size_t n = unhex(line + 2, bytes);
            if (n > 0 && bytes[n - 1] == 0)
                n--;
            enum rf_status st = rf_decode(bytes, n, &f);
            if (st == RF_OK) {
                printf("OK ");
                print_fields(&f);
            } else {
                printf("ERR %d\n", st);
            }
        } else if (line[0] == 'E') {
            unsigned v[10];
            int off;
            sscanf(line + 2, "%u %u %u %u %u %u %d %u %u %u", &v[0], &v[1], &v[2], &v[3], &v[4], &v[5], &off,
                   &v[7], &v[8], &v[9]);
            f = (rf_frame){.version = (uint8_t)v[0], .dst = (uint8_t)v[1], .src = (uint8_t)v[2],
                           .seq = (uint16_t)v[3], .type = (uint8_t)v[4], .omega_mhz = (uint16_t)v[5],
                           .offset_mrad = (int16_t)off, .last_seq = (uint16_t)v[7], .failsafe = (uint8_t)v[8],
                           .battery_mv = (uint16_t)v[9]};
            uint8_t out[RF_MAX_WIRE_SIZE];
            size_t n = rf_encode(&f, out, sizeof out);
            for (size_t i = 0; i < n; i++)
                printf("%02x", out[i]);
            printf("\n");
        } else if (line[0] == 'S') {
            size_t n = unhex(line + 2, bytes);
            rf_stream s;
            rf_stream_init(&s);
            for (size_t i = 0; i < n; i++) {
                int r = rf_stream_feed(&s, bytes[i], &f);
                if (r == RF_OK) {
                    printf("F ");
                    print_fields(&f);
                } else if (r > 0) {
                    printf("R %d\n", r);
                }
            }
            printf("END\n");
        }
        fflush(stdout);
    }
    return 0;
}
