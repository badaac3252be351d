/* SHA-256 per FIPS 180-4 §4.1.2, §4.2.2, §5.1.1, §6.2; HMAC per RFC 2104. */
#include "rf_sha256.h"

#include <string.h>

static const uint32_t K[64] = {
    0x428a2f98u, 0x71374491u, 0xb5c0fbcfu, 0xe9b5dba5u, 0x3956c25bu, 0x59f111f1u, 0x923f82a4u, 0xab1c5ed5u,
    0xd807aa98u, 0x12835b01u, 0x243185beu, 0x550c7dc3u, 0x72be5d74u, 0x80deb1feu, 0x9bdc06a7u, 0xc19bf174u,
    0xe49b69c1u, 0xefbe4786u, 0x0fc19dc6u, 0x240ca1ccu, 0x2de92c6fu, 0x4a7484aau, 0x5cb0a9dcu, 0x76f988dau,
    0x983e5152u, 0xa831c66du, 0xb00327c8u, 0xbf597fc7u, 0xc6e00bf3u, 0xd5a79147u, 0x06ca6351u, 0x14292967u,
    0x27b70a85u, 0x2e1b2138u, 0x4d2c6dfcu, 0x53380d13u, 0x650a7354u, 0x766a0abbu, 0x81c2c92eu, 0x92722c85u,
    0xa2bfe8a1u, 0xa81a664bu, 0xc24b8b70u, 0xc76c51a3u, 0xd192e819u, 0xd6990624u, 0xf40e3585u, 0x106aa070u,
    0x19a4c116u, 0x1e376c08u, 0x2748774cu, 0x34b0bcb5u, 0x391c0cb3u, 0x4ed8aa4au, 0x5b9cca4fu, 0x682e6ff3u,
    0x748f82eeu, 0x78a5636fu, 0x84c87814u, 0x8cc70208u, 0x90befffau, 0xa4506cebu, 0xbef9a3f7u, 0xc67178f2u};

static uint32_t rotr(uint32_t x, int n) { return (x >> n) | (x << (32 - n)); }

static void compress(uint32_t h[8], const uint8_t block[RF_SHA256_BLOCK])
{
    uint32_t w[64];
    for (int t = 0; t < 16; t++)
        w[t] = ((uint32_t)block[4 * t] << 24) | ((uint32_t)block[4 * t + 1] << 16) |
               ((uint32_t)block[4 * t + 2] << 8) | (uint32_t)block[4 * t + 3];
    for (int t = 16; t < 64; t++) {
        uint32_t s0 = rotr(w[t - 15], 7) ^ rotr(w[t - 15], 18) ^ (w[t - 15] >> 3);
        uint32_t s1 = rotr(w[t - 2], 17) ^ rotr(w[t - 2], 19) ^ (w[t - 2] >> 10);
        w[t] = w[t - 16] + s0 + w[t - 7] + s1;
    }
    uint32_t a = h[0], b = h[1], c = h[2], d = h[3], e = h[4], f = h[5], g = h[6], k = h[7];
    for (int t = 0; t < 64; t++) {
        uint32_t t1 = k + (rotr(e, 6) ^ rotr(e, 11) ^ rotr(e, 25)) + ((e & f) ^ (~e & g)) + K[t] + w[t];
        uint32_t t2 = (rotr(a, 2) ^ rotr(a, 13) ^ rotr(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
        k = g; g = f; f = e; e = d + t1;
        d = c; c = b; b = a; a = t1 + t2;
    }
    h[0] += a; h[1] += b; h[2] += c; h[3] += d; h[4] += e; h[5] += f; h[6] += g; h[7] += k;
}

void rf_sha256_init(rf_sha256 *s)
{
    static const uint32_t H0[8] = {0x6a09e667u, 0xbb67ae85u, 0x3c6ef372u, 0xa54ff53au,
                                   0x510e527fu, 0x9b05688cu, 0x1f83d9abu, 0x5be0cd19u};
    memcpy(s->h, H0, sizeof H0);
    s->length = 0;
    s->used = 0;
}

void rf_sha256_update(rf_sha256 *s, const uint8_t *data, size_t len)
{
    s->length += len;
    while (len > 0) {
        size_t n = RF_SHA256_BLOCK - s->used;
        if (n > len)
            n = len;
        memcpy(s->block + s->used, data, n);
        s->used += n;
        data += n;
        len -= n;
        if (s->used == RF_SHA256_BLOCK) {
            compress(s->h, s->block);
            s->used = 0;
        }
    }
}

void rf_sha256_final(rf_sha256 *s, uint8_t digest[RF_SHA256_SIZE])
{
    uint64_t bits = s->length * 8u;
    uint8_t pad = 0x80;
    rf_sha256_update(s, &pad, 1);
    pad = 0;
    while (s->used != RF_SHA256_BLOCK - 8)
        rf_sha256_update(s, &pad, 1);
    uint8_t len_be[8];
    for (int i = 0; i < 8; i++)
        len_be[i] = (uint8_t)(bits >> (56 - 8 * i));
    rf_sha256_update(s, len_be, 8);
    for (int i = 0; i < 8; i++)
        for (int j = 0; j < 4; j++)
            digest[4 * i + j] = (uint8_t)(s->h[i] >> (24 - 8 * j));
}

/* H((K0 ^ pad) || msg), the inner (pad 0x36) and outer (0x5c) hash of HMAC. */
static void padded_hash(const uint8_t k0[RF_SHA256_BLOCK], uint8_t pad, const uint8_t *msg, size_t len,
                        uint8_t digest[RF_SHA256_SIZE])
{
    uint8_t block[RF_SHA256_BLOCK];
    rf_sha256 s;
    for (size_t i = 0; i < RF_SHA256_BLOCK; i++)
        block[i] = k0[i] ^ pad;
    rf_sha256_init(&s);
    rf_sha256_update(&s, block, RF_SHA256_BLOCK);
    rf_sha256_update(&s, msg, len);
    rf_sha256_final(&s, digest);
}

void rf_hmac_sha256(const uint8_t *key, size_t key_len, const uint8_t *msg, size_t msg_len,
                    uint8_t mac[RF_SHA256_SIZE])
{
    uint8_t k0[RF_SHA256_BLOCK] = {0}, inner[RF_SHA256_SIZE];
    if (key_len > RF_SHA256_BLOCK) {
        rf_sha256 s;
        rf_sha256_init(&s);
        rf_sha256_update(&s, key, key_len);
        rf_sha256_final(&s, k0);
    } else {
        memcpy(k0, key, key_len);
    }
    padded_hash(k0, 0x36u, msg, msg_len, inner);
    padded_hash(k0, 0x5cu, inner, RF_SHA256_SIZE, mac);
}
