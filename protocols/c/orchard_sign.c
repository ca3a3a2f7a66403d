/**
 * @file orchard_sign.c
 *
 * @brief SHA-256 (FIPS 180-4), HMAC-SHA256 (RFC 2104), frame signatures and the replay window
 *        of SPEC.md 4.3. Hand-written, C99, no dynamic memory.
 */

#include "orchard_sign.h"

#include <string.h>

#include "orchard_wire.h"

static const uint32_t K[64] = {
    0x428a2f98u, 0x71374491u, 0xb5c0fbcfu, 0xe9b5dba5u, 0x3956c25bu, 0x59f111f1u, 0x923f82a4u, 0xab1c5ed5u,
    0xd807aa98u, 0x12835b01u, 0x243185beu, 0x550c7dc3u, 0x72be5d74u, 0x80deb1feu, 0x9bdc06a7u, 0xc19bf174u,
    0xe49b69c1u, 0xefbe4786u, 0x0fc19dc6u, 0x240ca1ccu, 0x2de92c6fu, 0x4a7484aau, 0x5cb0a9dcu, 0x76f988dau,
    0x983e5152u, 0xa831c66du, 0xb00327c8u, 0xbf597fc7u, 0xc6e00bf3u, 0xd5a79147u, 0x06ca6351u, 0x14292967u,
    0x27b70a85u, 0x2e1b2138u, 0x4d2c6dfcu, 0x53380d13u, 0x650a7354u, 0x766a0abbu, 0x81c2c92eu, 0x92722c85u,
    0xa2bfe8a1u, 0xa81a664bu, 0xc24b8b70u, 0xc76c51a3u, 0xd192e819u, 0xd6990624u, 0xf40e3585u, 0x106aa070u,
    0x19a4c116u, 0x1e376c08u, 0x2748774cu, 0x34b0bcb5u, 0x391c0cb3u, 0x4ed8aa4au, 0x5b9cca4fu, 0x682e6ff3u,
    0x748f82eeu, 0x78a5636fu, 0x84c87814u, 0x8cc70208u, 0x90befffau, 0xa4506cebu, 0xbef9a3f7u, 0xc67178f2u,
};

static uint32_t rotr(uint32_t x, unsigned n)
{
    return (x >> n) | (x << (32u - n));
}

static void sha256_compress(uint32_t state[8], const uint8_t block[ORCHARD_SHA256_BLOCK])
{
    uint32_t w[64];
    uint32_t a, b, c, d, e, f, g, h;
    unsigned i;
    for (i = 0u; i < 16u; i++) {
        w[i] = ((uint32_t)block[4u * i] << 24) | ((uint32_t)block[4u * i + 1u] << 16)
             | ((uint32_t)block[4u * i + 2u] << 8) | (uint32_t)block[4u * i + 3u];
    }
    for (i = 16u; i < 64u; i++) {
        uint32_t s0 = rotr(w[i - 15u], 7) ^ rotr(w[i - 15u], 18) ^ (w[i - 15u] >> 3);
        uint32_t s1 = rotr(w[i - 2u], 17) ^ rotr(w[i - 2u], 19) ^ (w[i - 2u] >> 10);
        w[i] = w[i - 16u] + s0 + w[i - 7u] + s1;
    }
    a = state[0]; b = state[1]; c = state[2]; d = state[3];
    e = state[4]; f = state[5]; g = state[6]; h = state[7];
    for (i = 0u; i < 64u; i++) {
        uint32_t t1 = h + (rotr(e, 6) ^ rotr(e, 11) ^ rotr(e, 25)) + ((e & f) ^ (~e & g)) + K[i] + w[i];
        uint32_t t2 = (rotr(a, 2) ^ rotr(a, 13) ^ rotr(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
        h = g; g = f; f = e; e = d + t1;
        d = c; c = b; b = a; a = t1 + t2;
    }
    state[0] += a; state[1] += b; state[2] += c; state[3] += d;
    state[4] += e; state[5] += f; state[6] += g; state[7] += h;
}

void orchard_sha256_init(orchard_sha256_t *ctx)
{
    static const uint32_t H0[8] = {
        0x6a09e667u, 0xbb67ae85u, 0x3c6ef372u, 0xa54ff53au, 0x510e527fu, 0x9b05688cu, 0x1f83d9abu, 0x5be0cd19u,
    };
    memcpy(ctx->state, H0, sizeof H0);
    ctx->length = 0u;
    ctx->used = 0u;
}

void orchard_sha256_update(orchard_sha256_t *ctx, const uint8_t *data, size_t size)
{
    ctx->length += size;
    while (size > 0u) {
        size_t take = ORCHARD_SHA256_BLOCK - ctx->used;
        if (take > size) {
            take = size;
        }
        memcpy(ctx->block + ctx->used, data, take);
        ctx->used += take;
        data += take;
        size -= take;
        if (ctx->used == ORCHARD_SHA256_BLOCK) {
            sha256_compress(ctx->state, ctx->block);
            ctx->used = 0u;
        }
    }
}

void orchard_sha256_final(orchard_sha256_t *ctx, uint8_t out[ORCHARD_SHA256_LENGTH])
{
    uint64_t bits = ctx->length * 8u;
    unsigned i;
    ctx->block[ctx->used++] = 0x80u;
    if (ctx->used > ORCHARD_SHA256_BLOCK - 8u) {
        memset(ctx->block + ctx->used, 0, ORCHARD_SHA256_BLOCK - ctx->used);
        sha256_compress(ctx->state, ctx->block);
        ctx->used = 0u;
    }
    memset(ctx->block + ctx->used, 0, ORCHARD_SHA256_BLOCK - 8u - ctx->used);
    for (i = 0u; i < 8u; i++) {
        ctx->block[ORCHARD_SHA256_BLOCK - 1u - i] = (uint8_t)(bits >> (8u * i));
    }
    sha256_compress(ctx->state, ctx->block);
    for (i = 0u; i < 8u; i++) {
        out[4u * i] = (uint8_t)(ctx->state[i] >> 24);
        out[4u * i + 1u] = (uint8_t)(ctx->state[i] >> 16);
        out[4u * i + 2u] = (uint8_t)(ctx->state[i] >> 8);
        out[4u * i + 3u] = (uint8_t)ctx->state[i];
    }
    memset(ctx, 0, sizeof *ctx);  /* no key material left on the stack */
}

void orchard_hmac_sha256(const uint8_t *key, size_t key_size, const uint8_t *msg, size_t msg_size,
                         uint8_t out[ORCHARD_SHA256_LENGTH])
{
    uint8_t k0[ORCHARD_SHA256_BLOCK];
    uint8_t pad[ORCHARD_SHA256_BLOCK];
    uint8_t inner[ORCHARD_SHA256_LENGTH];
    orchard_sha256_t ctx;
    unsigned i;
    memset(k0, 0, sizeof k0);
    if (key_size > ORCHARD_SHA256_BLOCK) {  /* a long key is hashed first (RFC 2104) */
        orchard_sha256_init(&ctx);
        orchard_sha256_update(&ctx, key, key_size);
        orchard_sha256_final(&ctx, k0);
    } else if (key_size > 0u) {
        memcpy(k0, key, key_size);
    }
    for (i = 0u; i < ORCHARD_SHA256_BLOCK; i++) {
        pad[i] = (uint8_t)(k0[i] ^ 0x36u);
    }
    orchard_sha256_init(&ctx);
    orchard_sha256_update(&ctx, pad, sizeof pad);
    orchard_sha256_update(&ctx, msg, msg_size);
    orchard_sha256_final(&ctx, inner);
    for (i = 0u; i < ORCHARD_SHA256_BLOCK; i++) {
        pad[i] = (uint8_t)(k0[i] ^ 0x5Cu);
    }
    orchard_sha256_init(&ctx);
    orchard_sha256_update(&ctx, pad, sizeof pad);
    orchard_sha256_update(&ctx, inner, sizeof inner);
    orchard_sha256_final(&ctx, out);
    memset(k0, 0, sizeof k0);
    memset(pad, 0, sizeof pad);
}

static void put_u48(uint8_t *dst, uint64_t value)
{
    unsigned i;
    for (i = 0u; i < 6u; i++) {
        dst[i] = (uint8_t)(value >> (8u * i));
    }
}

bool orchard_frame_tag(const uint8_t key[ORCHARD_KEY_LENGTH], uint8_t key_id, uint64_t timestamp, uint16_t can_id,
                       const uint8_t *data, size_t size, uint8_t out[ORCHARD_SHA256_LENGTH])
{
    uint8_t msg[3u + 8u + 1u + 6u];
    if (can_id > 0x7FFu || size > 8u || timestamp > ORCHARD_TIMESTAMP_MAX) {
        return false;
    }
    msg[0] = 0x01u;  /* the SIGNED flags byte */
    msg[1] = (uint8_t)(can_id & 0xFFu);
    msg[2] = (uint8_t)(can_id >> 8);
    if (size > 0u) {
        memcpy(msg + 3u, data, size);
    }
    msg[3u + size] = key_id;
    put_u48(msg + 4u + size, timestamp);
    orchard_hmac_sha256(key, ORCHARD_KEY_LENGTH, msg, 3u + size + 1u + 6u, out);
    return true;
}

bool orchard_sign_block(const uint8_t key[ORCHARD_KEY_LENGTH], uint8_t key_id, uint64_t timestamp, uint16_t can_id,
                        const uint8_t *data, size_t size, uint8_t out[ORCHARD_SIGN_BLOCK_LENGTH])
{
    uint8_t tag[ORCHARD_SHA256_LENGTH];
    if (!orchard_frame_tag(key, key_id, timestamp, can_id, data, size, tag)) {
        return false;
    }
    out[0] = key_id;
    put_u48(out + 1u, timestamp);
    memcpy(out + 7u, tag, ORCHARD_TAG_LENGTH);
    return true;
}

const char *orchard_auth_name(orchard_auth_t verdict)
{
    switch (verdict) {
    case ORCHARD_AUTH_OK: return "ok";
    case ORCHARD_AUTH_UNSIGNED: return "unsigned";
    case ORCHARD_AUTH_UNKNOWN_KEY: return "unknown_key";
    case ORCHARD_AUTH_BAD_SIGNATURE: return "bad_signature";
    case ORCHARD_AUTH_REPLAYED: return "replayed";
    }
    return "?";
}

void orchard_verifier_init(orchard_verifier_t *v, uint64_t window, size_t tag_length)
{
    memset(v, 0, sizeof *v);
    v->window = window;
    v->tag_length = tag_length;
}

bool orchard_verifier_add_key(orchard_verifier_t *v, uint8_t key_id, const uint8_t key[ORCHARD_KEY_LENGTH],
                              uint64_t last_accepted)
{
    size_t i;
    for (i = 0u; i < v->key_count && v->key_ids[i] != key_id; i++) {
    }
    if (i == ORCHARD_MAX_KEYS) {
        return false;
    }
    if (i == v->key_count) {
        v->key_count++;
    }
    v->key_ids[i] = key_id;
    memcpy(v->keys[i], key, ORCHARD_KEY_LENGTH);
    v->last[i] = last_accepted;
    v->accepted[i] = last_accepted != 0u;
    if (last_accepted > v->local) {
        v->local = last_accepted;
    }
    return true;
}

void orchard_verifier_set_time(orchard_verifier_t *v, uint64_t now)
{
    if (now > v->local) {
        v->local = now;
    }
}

static bool equal_constant_time(const uint8_t *a, const uint8_t *b, size_t size)
{
    uint8_t diff = 0u;
    size_t i;
    for (i = 0u; i < size; i++) {
        diff |= (uint8_t)(a[i] ^ b[i]);
    }
    return diff == 0u;
}

static orchard_auth_t classify(orchard_verifier_t *v, uint16_t can_id, const uint8_t *data, size_t size,
                               bool signed_frame, uint8_t key_id, uint64_t timestamp, const uint8_t *tag,
                               size_t tag_size)
{
    uint8_t expected[ORCHARD_SHA256_LENGTH];
    size_t i;
    if (!signed_frame) {
        return ORCHARD_AUTH_UNSIGNED;
    }
    for (i = 0u; i < v->key_count && v->key_ids[i] != key_id; i++) {
    }
    if (i == v->key_count) {
        return ORCHARD_AUTH_UNKNOWN_KEY;
    }
    if (tag_size != v->tag_length || tag == NULL
        || !orchard_frame_tag(v->keys[i], key_id, timestamp, can_id, data, size, expected)
        || !equal_constant_time(expected, tag, tag_size)) {
        return ORCHARD_AUTH_BAD_SIGNATURE;
    }
    if ((v->accepted[i] && timestamp <= v->last[i]) || timestamp + v->window < v->local) {
        return ORCHARD_AUTH_REPLAYED;
    }
    v->last[i] = timestamp;
    v->accepted[i] = true;
    if (timestamp > v->local) {
        v->local = timestamp;
    }
    return ORCHARD_AUTH_OK;
}

orchard_auth_t orchard_verify(orchard_verifier_t *v, uint16_t can_id, const uint8_t *data, size_t size,
                              bool signed_frame, uint8_t key_id, uint64_t timestamp, const uint8_t *tag,
                              size_t tag_size)
{
    orchard_auth_t verdict = classify(v, can_id, data, size, signed_frame, key_id, timestamp, tag, tag_size);
    v->counts[verdict]++;
    return verdict;
}

orchard_auth_t orchard_verify_block(orchard_verifier_t *v, uint16_t can_id, const uint8_t *data, size_t size,
                                    const uint8_t *block)
{
    uint64_t timestamp = 0u;
    unsigned i;
    if (block == NULL) {
        return orchard_verify(v, can_id, data, size, false, 0u, 0u, NULL, 0u);
    }
    for (i = 0u; i < 6u; i++) {
        timestamp |= (uint64_t)block[1u + i] << (8u * i);
    }
    return orchard_verify(v, can_id, data, size, true, block[0], timestamp, block + 7u, ORCHARD_TAG_LENGTH);
}

int orchard_signed_frame_decode(const uint8_t *encoded, size_t encoded_size, uint16_t *can_id, uint8_t *data,
                                size_t *size, uint8_t block[ORCHARD_SIGN_BLOCK_LENGTH], bool *signed_frame)
{
    uint8_t body[ORCHARD_MAX_ENCODED_LENGTH];
    int n;
    size_t len;
    int result = orchard_frame_decode(encoded, encoded_size, can_id, data, size);
    *signed_frame = false;
    if (result != ORCHARD_REJECT_SIGNED) {
        return result;  /* an unsigned frame, or rejected before the SIGNED flag was looked at */
    }
    n = orchard_cobs_decode(encoded, encoded_size, body);  /* valid: orchard_frame_decode got past it */
    if (n < (int)(ORCHARD_MIN_FRAME_LENGTH + ORCHARD_SIGN_BLOCK_LENGTH)) {
        return ORCHARD_REJECT_LENGTH;
    }
    len = (size_t)n - ORCHARD_MIN_FRAME_LENGTH - ORCHARD_SIGN_BLOCK_LENGTH;
    if (len > ORCHARD_MAX_DATA_LENGTH) {
        return ORCHARD_REJECT_LENGTH;
    }
    *can_id = (uint16_t)(body[1] | (body[2] << 8));
    memcpy(data, &body[3], len);
    *size = len;
    memcpy(block, &body[3u + len], ORCHARD_SIGN_BLOCK_LENGTH);
    *signed_frame = true;
    return ORCHARD_OK;
}
