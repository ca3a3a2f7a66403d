/**
 * @file orchard_sign.h
 *
 * @brief Orchard chassis protocol: authenticated host -> chassis frames (SPEC.md 4.3, 4.4).
 *
 * Hand-written, C99, no dynamic memory, no floating point. SHA-256 (FIPS 180-4), HMAC-SHA256
 * (RFC 2104, checked against the RFC 4231 vectors), the signature block of a frame, and the
 * receiver's verifier with its replay window (MAVLink 2 signing rules). The Python side is
 * protocols/signing.py; both pass protocols/vectors/signing.json.
 *
 * Firmware use: hold one orchard_verifier_t per link, set the key(s) from secure storage at boot,
 * restore each key's last accepted timestamp (persisted at least once a minute, MAVLink style),
 * and act on a host frame only when orchard_verify() returns ORCHARD_AUTH_OK.
 */

#ifndef ORCHARD_SIGN_H
#define ORCHARD_SIGN_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define ORCHARD_SHA256_LENGTH        (32u)
#define ORCHARD_SHA256_BLOCK         (64u)
#define ORCHARD_KEY_LENGTH           (32u)
#define ORCHARD_TIMESTAMP_MAX        (0xFFFFFFFFFFFFull)       /* 48 bits, 10 us units */
#define ORCHARD_TIMESTAMP_PER_SECOND (100000ull)
#define ORCHARD_TAG_LENGTH           (8u)  /* serial signature block */
#define ORCHARD_CAN_TAG_LENGTH       (5u)  /* CAN CommandSignature frame */
#define ORCHARD_SIGN_BLOCK_LENGTH    (15u) /* key_id + timestamp u48 + tag */
#define ORCHARD_DEFAULT_WINDOW       (60ull * ORCHARD_TIMESTAMP_PER_SECOND)
#ifndef ORCHARD_MAX_KEYS
#define ORCHARD_MAX_KEYS             (4u)  /* keys one verifier holds (rotation) */
#endif

/** A receiver's verdict; names match the Python AuthVerdict values and the link counters. */
typedef enum {
    ORCHARD_AUTH_OK = 0,
    ORCHARD_AUTH_UNSIGNED = 1,
    ORCHARD_AUTH_UNKNOWN_KEY = 2,
    ORCHARD_AUTH_BAD_SIGNATURE = 3,
    ORCHARD_AUTH_REPLAYED = 4
} orchard_auth_t;

/** "ok", "unsigned", "unknown_key", "bad_signature", "replayed". */
const char *orchard_auth_name(orchard_auth_t verdict);

typedef struct {
    uint32_t state[8];
    uint64_t length;                      /* bytes hashed so far */
    uint8_t block[ORCHARD_SHA256_BLOCK];
    size_t used;                          /* bytes waiting in block */
} orchard_sha256_t;

void orchard_sha256_init(orchard_sha256_t *ctx);
void orchard_sha256_update(orchard_sha256_t *ctx, const uint8_t *data, size_t size);
void orchard_sha256_final(orchard_sha256_t *ctx, uint8_t out[ORCHARD_SHA256_LENGTH]);

/** HMAC-SHA256 of msg under a key of any length (RFC 2104). */
void orchard_hmac_sha256(const uint8_t *key, size_t key_size, const uint8_t *msg, size_t msg_size,
                         uint8_t out[ORCHARD_SHA256_LENGTH]);

/**
 * The full HMAC-SHA256 tag of a frame: over 0x01 | can_id u16 LE | data | key_id | timestamp u48 LE.
 * Returns false (out untouched) for an id above 0x7FF, more than 8 data bytes or a timestamp
 * above 48 bits.
 */
bool orchard_frame_tag(const uint8_t key[ORCHARD_KEY_LENGTH], uint8_t key_id, uint64_t timestamp, uint16_t can_id,
                       const uint8_t *data, size_t size, uint8_t out[ORCHARD_SHA256_LENGTH]);

/** The 15-byte signature block: key_id, timestamp u48 LE, first 8 bytes of the tag. */
bool orchard_sign_block(const uint8_t key[ORCHARD_KEY_LENGTH], uint8_t key_id, uint64_t timestamp, uint16_t can_id,
                        const uint8_t *data, size_t size, uint8_t out[ORCHARD_SIGN_BLOCK_LENGTH]);

/** The receiver's keys and replay state. Zero it with orchard_verifier_init before use. */
typedef struct {
    uint8_t keys[ORCHARD_MAX_KEYS][ORCHARD_KEY_LENGTH];
    uint8_t key_ids[ORCHARD_MAX_KEYS];
    uint64_t last[ORCHARD_MAX_KEYS];      /* last accepted timestamp per key */
    bool accepted[ORCHARD_MAX_KEYS];      /* whether last[] holds one */
    size_t key_count;
    uint64_t local;                       /* the receiver's own timestamp [10 us] */
    uint64_t window;                      /* [10 us] */
    size_t tag_length;                    /* 8 on serial links, 5 on CAN */
    uint32_t counts[5];                   /* per orchard_auth_t */
} orchard_verifier_t;

/** An empty verifier: no keys, the given window [10 us] and tag length (1..32). */
void orchard_verifier_init(orchard_verifier_t *v, uint64_t window, size_t tag_length);

/** Add a key (or replace the key of an id); last_accepted 0 = none yet. False when full. */
bool orchard_verifier_add_key(orchard_verifier_t *v, uint8_t key_id, const uint8_t key[ORCHARD_KEY_LENGTH],
                              uint64_t last_accepted);

/** Raise the receiver's own timestamp (e.g. from GNSS time); it never goes back. */
void orchard_verifier_set_time(orchard_verifier_t *v, uint64_t now);

/**
 * The verdict on one received frame; only ORCHARD_AUTH_OK advances the replay state.
 * signed_frame false: the frame carried no signature (key_id, timestamp, tag are ignored).
 * Checks, in order: unsigned, unknown_key, bad_signature (tag length or value, compared in
 * constant time), replayed (timestamp not above the key's last accepted one, or more than the
 * window behind the receiver's own timestamp).
 */
orchard_auth_t orchard_verify(orchard_verifier_t *v, uint16_t can_id, const uint8_t *data, size_t size,
                              bool signed_frame, uint8_t key_id, uint64_t timestamp, const uint8_t *tag,
                              size_t tag_size);

/** orchard_verify on a 15-byte serial signature block (NULL: unsigned). */
orchard_auth_t orchard_verify_block(orchard_verifier_t *v, uint16_t can_id, const uint8_t *data, size_t size,
                                    const uint8_t *block);

/**
 * Decode one COBS-encoded serial frame (without delimiters) for a receiver holding a key: as
 * orchard_frame_decode (orchard_wire.h), but a signed frame is returned with its 15-byte block
 * (*signed_frame true) instead of rejected; ORCHARD_REJECT_LENGTH when its data and block are not
 * 15..23 bytes. Returns ORCHARD_OK or a negative orchard_result_t. Verify the frame with
 * orchard_verify_block(v, *can_id, data, *size, *signed_frame ? block : NULL) before acting on it.
 */
int orchard_signed_frame_decode(const uint8_t *encoded, size_t encoded_size, uint16_t *can_id, uint8_t *data,
                                size_t *size, uint8_t block[ORCHARD_SIGN_BLOCK_LENGTH], bool *signed_frame);

#endif /* ORCHARD_SIGN_H */
