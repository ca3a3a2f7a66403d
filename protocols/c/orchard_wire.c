/**
 * @file orchard_wire.c
 *
 * @brief E2E protection and serial framing of the orchard chassis protocol (see orchard_wire.h).
 */

#include <string.h>

#include "orchard_wire.h"

const char *orchard_result_name(int result)
{
    switch (result) {
    case ORCHARD_OK: return "ok";
    case ORCHARD_PENDING: return "pending";
    case ORCHARD_REJECT_COBS: return "cobs";
    case ORCHARD_REJECT_SHORT: return "short";
    case ORCHARD_REJECT_LONG: return "long";
    case ORCHARD_REJECT_CRC: return "crc";
    case ORCHARD_REJECT_FLAGS: return "flags";
    case ORCHARD_REJECT_CAN_ID: return "can_id";
    case ORCHARD_REJECT_LENGTH: return "length";
    case ORCHARD_REJECT_SIGNED: return "signed";
    case ORCHARD_REJECT_UNKNOWN_ID: return "unknown_id";
    case ORCHARD_REJECT_E2E_CRC: return "e2e_crc";
    case ORCHARD_REJECT_RANGE: return "range";
    default: return "unknown";
    }
}

static uint8_t crc8_update(uint8_t crc, const uint8_t *data, size_t size)
{
    for (size_t i = 0; i < size; i++) {
        crc ^= data[i];
        for (int bit = 0; bit < 8; bit++) {
            crc = (crc & 0x80u) ? (uint8_t)((crc << 1) ^ 0x2Fu) : (uint8_t)(crc << 1);
        }
    }
    return crc;
}

uint8_t orchard_crc8_autosar(const uint8_t *data, size_t size)
{
    return (uint8_t)(crc8_update(0xFFu, data, size) ^ 0xFFu);
}

uint16_t orchard_crc16_ccitt(const uint8_t *data, size_t size)
{
    uint16_t crc = 0xFFFFu;
    for (size_t i = 0; i < size; i++) {
        crc ^= (uint16_t)(data[i] << 8);
        for (int bit = 0; bit < 8; bit++) {
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
        }
    }
    return crc;
}

uint8_t orchard_e2e_crc(uint16_t can_id, const uint8_t *data, size_t size)
{
    const uint8_t id[2] = { (uint8_t)(can_id & 0xFFu), (uint8_t)(can_id >> 8) };
    uint8_t crc = crc8_update(0xFFu, id, 2u);
    if (size > 1u) {
        crc = crc8_update(crc, &data[1], size - 1u);
    }
    return (uint8_t)(crc ^ 0xFFu);
}

void orchard_e2e_protect(uint16_t can_id, uint8_t *data, size_t size, uint8_t counter)
{
    data[1] = (uint8_t)((data[1] & 0xF0u) | (counter & 0x0Fu));
    data[0] = orchard_e2e_crc(can_id, data, size);
}

bool orchard_e2e_crc_ok(uint16_t can_id, const uint8_t *data, size_t size)
{
    return size >= 2u && data[0] == orchard_e2e_crc(can_id, data, size);
}

uint8_t orchard_e2e_counter(const uint8_t *data)
{
    return (uint8_t)(data[1] & 0x0Fu);
}

void orchard_e2e_reset(orchard_e2e_state_t *state)
{
    state->seen = false;
    state->last = 0u;
}

orchard_e2e_verdict_t orchard_e2e_check(orchard_e2e_state_t *state, uint8_t counter, uint8_t max_delta)
{
    orchard_e2e_verdict_t verdict;
    counter &= 0x0Fu;
    if (!state->seen) {
        verdict = ORCHARD_E2E_FIRST;
    } else {
        uint8_t delta = (uint8_t)((counter - state->last) & 0x0Fu);
        if (delta == 1u) {
            verdict = ORCHARD_E2E_OK;
        } else if (delta == 0u) {
            verdict = ORCHARD_E2E_REPEATED;
        } else if (delta <= max_delta) {
            verdict = ORCHARD_E2E_LOST;
        } else {
            verdict = ORCHARD_E2E_WRONG_SEQUENCE;
        }
    }
    state->seen = true;
    state->last = counter;
    return verdict;
}

const char *orchard_e2e_verdict_name(orchard_e2e_verdict_t verdict)
{
    switch (verdict) {
    case ORCHARD_E2E_FIRST: return "first";
    case ORCHARD_E2E_OK: return "ok";
    case ORCHARD_E2E_REPEATED: return "repeated";
    case ORCHARD_E2E_LOST: return "lost";
    case ORCHARD_E2E_WRONG_SEQUENCE: return "wrong_sequence";
    default: return "unknown";
    }
}

size_t orchard_cobs_encode(const uint8_t *src, size_t size, uint8_t *dst)
{
    size_t code_at = 0u;   /* where the current block's code byte goes */
    size_t out = 1u;
    uint8_t code = 1u;
    for (size_t i = 0; i < size; i++) {
        if (src[i] == 0u) {
            dst[code_at] = code;
            code_at = out++;
            code = 1u;
        } else {
            dst[out++] = src[i];
            code++;
            if (code == 0xFFu) {
                dst[code_at] = code;
                code_at = out++;
                code = 1u;
            }
        }
    }
    dst[code_at] = code;
    return out;
}

int orchard_cobs_decode(const uint8_t *src, size_t size, uint8_t *dst)
{
    size_t i = 0u;
    size_t out = 0u;
    while (i < size) {
        uint8_t code = src[i];
        size_t end = i + code;
        if (code == 0u || end > size) {
            return ORCHARD_REJECT_COBS;
        }
        for (size_t j = i + 1u; j < end; j++) {
            dst[out++] = src[j];
        }
        i = end;
        if (code != 0xFFu && i < size) {
            dst[out++] = 0u;
        }
    }
    return (int)out;
}

int orchard_frame_encode(uint16_t can_id, const uint8_t *data, size_t size, uint8_t *dst)
{
    uint8_t body[3u + ORCHARD_MAX_DATA_LENGTH + 2u];
    if (can_id > ORCHARD_MAX_CAN_ID) {
        return ORCHARD_REJECT_CAN_ID;
    }
    if (size > ORCHARD_MAX_DATA_LENGTH) {
        return ORCHARD_REJECT_LENGTH;
    }
    body[0] = 0u;
    body[1] = (uint8_t)(can_id & 0xFFu);
    body[2] = (uint8_t)(can_id >> 8);
    memcpy(&body[3], data, size);
    uint16_t crc = orchard_crc16_ccitt(body, 3u + size);
    body[3u + size] = (uint8_t)(crc & 0xFFu);
    body[4u + size] = (uint8_t)(crc >> 8);
    dst[0] = 0u;
    size_t n = orchard_cobs_encode(body, 5u + size, &dst[1]);
    dst[1u + n] = 0u;
    return (int)(n + 2u);
}

int orchard_frame_decode(const uint8_t *encoded, size_t encoded_size,
                         uint16_t *can_id, uint8_t *data, size_t *size)
{
    uint8_t body[ORCHARD_MAX_ENCODED_LENGTH];
    if (encoded_size > ORCHARD_MAX_ENCODED_LENGTH) {
        return ORCHARD_REJECT_LONG;
    }
    int n = orchard_cobs_decode(encoded, encoded_size, body);
    if (n < 0) {
        return n;
    }
    if ((size_t)n < ORCHARD_MIN_FRAME_LENGTH) {
        return ORCHARD_REJECT_SHORT;
    }
    uint16_t crc = (uint16_t)(body[n - 2] | (body[n - 1] << 8));
    if (orchard_crc16_ccitt(body, (size_t)n - 2u) != crc) {
        return ORCHARD_REJECT_CRC;
    }
    if (body[0] & ORCHARD_FLAGS_RESERVED) {
        return ORCHARD_REJECT_FLAGS;
    }
    uint16_t id = (uint16_t)(body[1] | (body[2] << 8));
    if (id > ORCHARD_MAX_CAN_ID) {
        return ORCHARD_REJECT_CAN_ID;
    }
    if (body[0] & ORCHARD_FLAG_SIGNED) {
        return ORCHARD_REJECT_SIGNED;
    }
    size_t len = (size_t)n - ORCHARD_MIN_FRAME_LENGTH;
    if (len > ORCHARD_MAX_DATA_LENGTH) {
        return ORCHARD_REJECT_LENGTH;
    }
    *can_id = id;
    memcpy(data, &body[3], len);
    *size = len;
    return ORCHARD_OK;
}

void orchard_frame_decoder_init(orchard_frame_decoder_t *decoder)
{
    decoder->len = 0u;
    decoder->discarding = false;
}

int orchard_frame_decoder_push(orchard_frame_decoder_t *decoder, uint8_t byte,
                               uint16_t *can_id, uint8_t *data, size_t *size)
{
    if (byte == 0u) {
        size_t len = decoder->len;
        bool skip = decoder->discarding;
        decoder->len = 0u;
        decoder->discarding = false;
        if (skip || len == 0u) {
            return ORCHARD_PENDING;
        }
        return orchard_frame_decode(decoder->buf, len, can_id, data, size);
    }
    if (decoder->discarding) {
        return ORCHARD_PENDING;
    }
    if (decoder->len == ORCHARD_MAX_ENCODED_LENGTH) {
        decoder->len = 0u;
        decoder->discarding = true;
        return ORCHARD_REJECT_LONG;
    }
    decoder->buf[decoder->len++] = byte;
    return ORCHARD_PENDING;
}
