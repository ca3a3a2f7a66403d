/**
 * @file orchard_wire.h
 *
 * @brief Orchard chassis protocol: E2E CRC-8 and rolling counter, serial framing (COBS + CRC-16).
 *
 * Hand-written; the message layouts are in the cantools-generated orchard.h. SPEC.md describes
 * every byte. No dynamic memory, no floating point, C99.
 */

#ifndef ORCHARD_WIRE_H
#define ORCHARD_WIRE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define ORCHARD_FLAG_SIGNED        (0x01u)
#define ORCHARD_FLAGS_RESERVED     (0xFEu)
#define ORCHARD_MAX_CAN_ID         (0x7FFu)
#define ORCHARD_MAX_DATA_LENGTH    (8u)
#define ORCHARD_SIGNATURE_LENGTH   (15u)
#define ORCHARD_MIN_FRAME_LENGTH   (5u)   /* flags + id + crc16 */
#define ORCHARD_MAX_FRAME_LENGTH   (3u + ORCHARD_MAX_DATA_LENGTH + ORCHARD_SIGNATURE_LENGTH + 2u)
#define ORCHARD_MAX_ENCODED_LENGTH (ORCHARD_MAX_FRAME_LENGTH + 1u)
/** Largest serial frame on the wire: both delimiters and the COBS-encoded frame. */
#define ORCHARD_MAX_WIRE_LENGTH    (ORCHARD_MAX_ENCODED_LENGTH + 2u)
#define ORCHARD_COUNTER_MODULO     (16u)

/** Why a frame was rejected; the names match the Python receivers' counters. */
typedef enum {
    ORCHARD_OK = 0,
    ORCHARD_PENDING = 1,        /* streaming decoder: no complete frame yet */
    ORCHARD_REJECT_COBS = -1,
    ORCHARD_REJECT_SHORT = -2,
    ORCHARD_REJECT_LONG = -3,
    ORCHARD_REJECT_CRC = -4,
    ORCHARD_REJECT_FLAGS = -5,
    ORCHARD_REJECT_CAN_ID = -6,
    ORCHARD_REJECT_LENGTH = -7,
    ORCHARD_REJECT_SIGNED = -8,
    ORCHARD_REJECT_UNKNOWN_ID = -9,
    ORCHARD_REJECT_E2E_CRC = -10,
    ORCHARD_REJECT_RANGE = -11
} orchard_result_t;

/** The reason key of a result ("crc", "cobs", ...; "ok", "pending"). */
const char *orchard_result_name(int result);

/** CRC-8/AUTOSAR (AUTOSAR CRC8H2F): poly 0x2F, init 0xFF, xorout 0xFF; check("123456789") = 0xDF. */
uint8_t orchard_crc8_autosar(const uint8_t *data, size_t size);

/** CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no xorout; check = 0x29B1. */
uint16_t orchard_crc16_ccitt(const uint8_t *data, size_t size);

/** The E2E CRC-8 of a CAN payload: over the id (2 bytes, little-endian) and data[1..size-1]. */
uint8_t orchard_e2e_crc(uint16_t can_id, const uint8_t *data, size_t size);

/** Set the counter (bits 8..11) and the CRC (byte 0) of a packed payload of size >= 2. */
void orchard_e2e_protect(uint16_t can_id, uint8_t *data, size_t size, uint8_t counter);

/** True when byte 0 of the payload is its E2E CRC. */
bool orchard_e2e_crc_ok(uint16_t can_id, const uint8_t *data, size_t size);

/** The rolling counter of a payload (bits 8..11). */
uint8_t orchard_e2e_counter(const uint8_t *data);

typedef enum {
    ORCHARD_E2E_FIRST = 0,
    ORCHARD_E2E_OK = 1,
    ORCHARD_E2E_REPEATED = 2,
    ORCHARD_E2E_LOST = 3,
    ORCHARD_E2E_WRONG_SEQUENCE = 4
} orchard_e2e_verdict_t;

/** Per-CAN-id receiver state; zero-initialise (or call orchard_e2e_reset) before use. */
typedef struct {
    bool seen;
    uint8_t last;
} orchard_e2e_state_t;

void orchard_e2e_reset(orchard_e2e_state_t *state);

/** Classify a counter against the last one of the same id (SPEC.md 2.2) and remember it. */
orchard_e2e_verdict_t orchard_e2e_check(orchard_e2e_state_t *state, uint8_t counter, uint8_t max_delta);

/** "ok", "repeated", "lost", "wrong_sequence", "first". */
const char *orchard_e2e_verdict_name(orchard_e2e_verdict_t verdict);

/** COBS-encode size bytes into dst (capacity >= size + 1 + size / 254); returns the encoded size. */
size_t orchard_cobs_encode(const uint8_t *src, size_t size, uint8_t *dst);

/** COBS-decode into dst (capacity >= size); returns the decoded size or ORCHARD_REJECT_COBS. */
int orchard_cobs_decode(const uint8_t *src, size_t size, uint8_t *dst);

/**
 * Write the serial frame of one CAN frame, 0x00 COBS(flags id data crc16) 0x00, into dst
 * (capacity >= ORCHARD_MAX_WIRE_LENGTH). Returns the number of bytes, or a negative result for an
 * id above 0x7FF or more than 8 data bytes.
 */
int orchard_frame_encode(uint16_t can_id, const uint8_t *data, size_t size, uint8_t *dst);

/**
 * Decode one COBS-encoded frame without delimiters. On ORCHARD_OK sets *can_id, copies the
 * payload into data (capacity 8) and sets *size.
 */
int orchard_frame_decode(const uint8_t *encoded, size_t encoded_size,
                         uint16_t *can_id, uint8_t *data, size_t *size);

/** Streaming receiver, fed one byte at a time (e.g. from the UART interrupt). */
typedef struct {
    uint8_t buf[ORCHARD_MAX_ENCODED_LENGTH];
    size_t len;
    bool discarding;
} orchard_frame_decoder_t;

void orchard_frame_decoder_init(orchard_frame_decoder_t *decoder);

/**
 * Push one received byte. Returns ORCHARD_PENDING while a frame is incomplete, ORCHARD_OK when a
 * frame completed (outputs set as in orchard_frame_decode), or a negative reason when a frame was
 * rejected. A run longer than the largest frame is rejected once (ORCHARD_REJECT_LONG) and skipped
 * up to the next delimiter.
 */
int orchard_frame_decoder_push(orchard_frame_decoder_t *decoder, uint8_t byte,
                               uint16_t *can_id, uint8_t *data, size_t *size);

#endif
