/* SHA-256 (FIPS 180-4) and HMAC-SHA256 (RFC 2104) for the RF frame MAC.
 * Written from the standards for this codec (C99, no dynamic memory); checked against the
 * FIPS 180-4 example vectors and the RFC 4231 HMAC-SHA256 test cases in
 * tests/comms/test_firmware_codec.py. */
#ifndef RF_SHA256_H
#define RF_SHA256_H

#include <stddef.h>
#include <stdint.h>

#define RF_SHA256_SIZE 32u
#define RF_SHA256_BLOCK 64u

typedef struct {
    uint32_t h[8];
    uint64_t length; /* bytes hashed so far */
    uint8_t block[RF_SHA256_BLOCK];
    size_t used; /* bytes in block */
} rf_sha256;

void rf_sha256_init(rf_sha256 *s);
void rf_sha256_update(rf_sha256 *s, const uint8_t *data, size_t len);
void rf_sha256_final(rf_sha256 *s, uint8_t digest[RF_SHA256_SIZE]);
/* HMAC-SHA256 of `msg` under `key` (any length; keys longer than a block are hashed first). */
void rf_hmac_sha256(const uint8_t *key, size_t key_len, const uint8_t *msg, size_t msg_len,
                    uint8_t mac[RF_SHA256_SIZE]);

#endif
