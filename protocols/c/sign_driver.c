/**
 * @file sign_driver.c
 *
 * @brief Runs orchard_sign.c on commands read from stdin, one per line, and prints one result line
 *        each. The Python test suite feeds it protocols/vectors/signing.json and compares.
 *
 *   H <key hex> <data hex>                            -> <HMAC-SHA256 hex>
 *   M <key hex> <key_id> <timestamp> <can_id> <data>  -> <full frame tag hex> <signature block hex> | ERR
 *   I <window> <tag_length>                           -> OK  (a new, empty verifier)
 *   K <key_id> <key hex> <last accepted>              -> OK | ERR
 *   T <now>                                           -> OK  (the receiver's own timestamp)
 *   V <can_id> <data> <key_id> <timestamp> <tag hex>  -> verdict name
 *   U <can_id> <data>                                 -> verdict name (an unsigned frame)
 *   F <COBS-encoded frame hex, no delimiters>         -> OK <can_id> <data> <block or -> | ERR <reason>
 *
 * Hex "-" is empty; numbers are decimal.
 */

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "orchard_sign.h"
#include "orchard_wire.h"

#define LINE_MAX_CHARS (1u << 14)

static size_t parse_hex(const char *hex, uint8_t *out, size_t capacity)
{
    size_t n = 0u;
    if (strcmp(hex, "-") == 0) {
        return 0u;
    }
    while (hex[0] != '\0' && hex[1] != '\0' && n < capacity) {
        char pair[3] = { hex[0], hex[1], '\0' };
        out[n++] = (uint8_t)strtoul(pair, NULL, 16);
        hex += 2;
    }
    return n;
}

static void print_hex(const uint8_t *data, size_t size)
{
    size_t i;
    for (i = 0u; i < size; i++) {
        printf("%02x", data[i]);
    }
}

static char *next_word(void)
{
    char *word = strtok(NULL, " \n");
    return word != NULL ? word : "-";
}

int main(void)
{
    static char line[LINE_MAX_CHARS];
    static uint8_t key[512], data[1024], tag[64];
    orchard_verifier_t verifier;
    orchard_verifier_init(&verifier, ORCHARD_DEFAULT_WINDOW, ORCHARD_TAG_LENGTH);
    while (fgets(line, sizeof line, stdin) != NULL) {
        char *cmd = strtok(line, " \n");
        if (cmd == NULL) {
            continue;
        }
        if (strcmp(cmd, "H") == 0) {
            size_t key_size = parse_hex(next_word(), key, sizeof key);
            size_t size = parse_hex(next_word(), data, sizeof data);
            uint8_t out[ORCHARD_SHA256_LENGTH];
            orchard_hmac_sha256(key, key_size, data, size, out);
            print_hex(out, sizeof out);
        } else if (strcmp(cmd, "M") == 0) {
            uint8_t full[ORCHARD_SHA256_LENGTH], block[ORCHARD_SIGN_BLOCK_LENGTH];
            size_t size;
            uint8_t key_id;
            uint64_t ts;
            uint16_t can_id;
            parse_hex(next_word(), key, ORCHARD_KEY_LENGTH);
            key_id = (uint8_t)strtoul(next_word(), NULL, 10);
            ts = strtoull(next_word(), NULL, 10);
            can_id = (uint16_t)strtoul(next_word(), NULL, 10);
            size = parse_hex(next_word(), data, sizeof data);
            if (orchard_frame_tag(key, key_id, ts, can_id, data, size, full)
                && orchard_sign_block(key, key_id, ts, can_id, data, size, block)) {
                print_hex(full, sizeof full);
                printf(" ");
                print_hex(block, sizeof block);
            } else {
                printf("ERR");
            }
        } else if (strcmp(cmd, "I") == 0) {
            uint64_t window = strtoull(next_word(), NULL, 10);
            size_t tag_length = (size_t)strtoul(next_word(), NULL, 10);
            orchard_verifier_init(&verifier, window, tag_length);
            printf("OK");
        } else if (strcmp(cmd, "K") == 0) {
            uint8_t key_id = (uint8_t)strtoul(next_word(), NULL, 10);
            uint64_t last;
            parse_hex(next_word(), key, ORCHARD_KEY_LENGTH);
            last = strtoull(next_word(), NULL, 10);
            printf(orchard_verifier_add_key(&verifier, key_id, key, last) ? "OK" : "ERR");
        } else if (strcmp(cmd, "T") == 0) {
            orchard_verifier_set_time(&verifier, strtoull(next_word(), NULL, 10));
            printf("OK");
        } else if (strcmp(cmd, "V") == 0) {
            uint16_t can_id = (uint16_t)strtoul(next_word(), NULL, 10);
            size_t size = parse_hex(next_word(), data, sizeof data);
            uint8_t key_id = (uint8_t)strtoul(next_word(), NULL, 10);
            uint64_t ts = strtoull(next_word(), NULL, 10);
            size_t tag_size = parse_hex(next_word(), tag, sizeof tag);
            printf("%s", orchard_auth_name(orchard_verify(&verifier, can_id, data, size, true, key_id, ts, tag,
                                                          tag_size)));
        } else if (strcmp(cmd, "U") == 0) {
            uint16_t can_id = (uint16_t)strtoul(next_word(), NULL, 10);
            size_t size = parse_hex(next_word(), data, sizeof data);
            printf("%s", orchard_auth_name(orchard_verify(&verifier, can_id, data, size, false, 0u, 0u, NULL, 0u)));
        } else if (strcmp(cmd, "F") == 0) {
            uint8_t encoded[256], payload[8], block[ORCHARD_SIGN_BLOCK_LENGTH];
            size_t encoded_size = parse_hex(next_word(), encoded, sizeof encoded), size = 0u;
            uint16_t can_id = 0u;
            bool signed_frame = false;
            int result = orchard_signed_frame_decode(encoded, encoded_size, &can_id, payload, &size, block,
                                                     &signed_frame);
            if (result == ORCHARD_OK) {
                printf("OK %u ", (unsigned)can_id);
                if (size > 0u) {
                    print_hex(payload, size);
                } else {
                    printf("-");
                }
                printf(" ");
                if (signed_frame) {
                    print_hex(block, sizeof block);
                } else {
                    printf("-");
                }
            } else {
                printf("ERR %s", orchard_result_name(result));
            }
        } else {
            printf("ERR unknown command %s", cmd);
        }
        printf("\n");
    }
    return 0;
}
