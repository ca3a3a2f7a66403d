/**
 * @file vector_driver.c
 *
 * @brief Runs the firmware C code (generated orchard.c and orchard_messages.c, hand-written
 *        orchard_wire.c) on commands read from stdin, one per line, and prints one result line each.
 *        The Python test suite feeds it the JSON files of protocols/vectors and compares.
 *
 *   E <name> <counter> <value>...  ->  OK <can_id> <data hex> <serial frame hex> | ERR <reason>
 *   D <can_id> <data hex or ->     ->  OK <counter> <value>... (%.17g)           | ERR <reason>
 *   S <stream hex>                 ->  F <can_id> <data hex> / R <reason> per frame, then END
 *   Q <max_delta> <counter>...     ->  one E2E verdict name per counter
 *   C <hex>                        ->  <crc8_autosar> <crc16_ccitt>
 */

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "orchard_messages.h"
#include "orchard_version.h"
#include "orchard_wire.h"

#define LINE_MAX_CHARS (1u << 16)
#define MAX_FIELDS (8u)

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
    if (size == 0u) {
        printf("-");
    }
    for (size_t i = 0; i < size; i++) {
        printf("%02x", data[i]);
    }
}

static void cmd_encode(char *args)
{
    char *name = strtok(args, " ");
    char *counter_s = strtok(NULL, " ");
    const orchard_message_info_t *info = name ? orchard_message_by_name(name) : NULL;
    double phys[MAX_FIELDS];
    uint8_t data[8];
    uint8_t wire[ORCHARD_MAX_WIRE_LENGTH];
    if (info == NULL || counter_s == NULL) {
        printf("ERR usage\n");
        return;
    }
    for (size_t i = 0; i < info->field_count; i++) {
        char *v = strtok(NULL, " ");
        phys[i] = v ? strtod(v, NULL) : 0.0;
    }
    int size = info->encode(phys, (uint8_t)atoi(counter_s), data);
    if (size < 0) {
        printf("ERR %s\n", orchard_result_name(size));
        return;
    }
    int n = orchard_frame_encode(info->frame_id, data, (size_t)size, wire);
    printf("OK %u ", (unsigned)info->frame_id);
    print_hex(data, (size_t)size);
    printf(" ");
    print_hex(wire, (size_t)n);
    printf("\n");
}

static void cmd_decode(char *args)
{
    char *id_s = strtok(args, " ");
    char *hex = strtok(NULL, " ");
    uint8_t data[64];
    double phys[MAX_FIELDS];
    uint8_t counter = 0u;
    if (id_s == NULL || hex == NULL) {
        printf("ERR usage\n");
        return;
    }
    size_t size = parse_hex(hex, data, sizeof(data));
    const orchard_message_info_t *info = orchard_message_by_id((uint16_t)atoi(id_s));
    if (info == NULL) {
        printf("ERR %s\n", orchard_result_name(ORCHARD_REJECT_UNKNOWN_ID));
        return;
    }
    int result = info->decode(data, size, phys, &counter);
    if (result != ORCHARD_OK) {
        printf("ERR %s\n", orchard_result_name(result));
        return;
    }
    printf("OK %u", (unsigned)counter);
    for (size_t i = 0; i < info->field_count; i++) {
        printf(" %.17g", phys[i]);
    }
    printf("\n");
}

static void cmd_stream(char *args)
{
    static uint8_t stream[LINE_MAX_CHARS / 2u];
    orchard_frame_decoder_t decoder;
    char *hex = strtok(args, " ");
    size_t size = hex ? parse_hex(hex, stream, sizeof(stream)) : 0u;
    orchard_frame_decoder_init(&decoder);
    for (size_t i = 0; i < size; i++) {
        uint16_t can_id;
        uint8_t data[ORCHARD_MAX_DATA_LENGTH];
        size_t n;
        int result = orchard_frame_decoder_push(&decoder, stream[i], &can_id, data, &n);
        if (result == ORCHARD_OK) {
            printf("F %u ", (unsigned)can_id);
            print_hex(data, n);
            printf("\n");
        } else if (result != ORCHARD_PENDING) {
            printf("R %s\n", orchard_result_name(result));
        }
    }
    printf("END\n");
}

static void cmd_sequence(char *args)
{
    orchard_e2e_state_t state;
    char *tok = strtok(args, " ");
    uint8_t max_delta = (uint8_t)(tok ? atoi(tok) : 1);
    const char *sep = "";
    orchard_e2e_reset(&state);
    while ((tok = strtok(NULL, " ")) != NULL) {
        printf("%s%s", sep, orchard_e2e_verdict_name(orchard_e2e_check(&state, (uint8_t)atoi(tok), max_delta)));
        sep = " ";
    }
    printf("\n");
}

static void cmd_crc(char *args)
{
    static uint8_t data[LINE_MAX_CHARS / 2u];
    char *hex = strtok(args, " ");
    size_t size = hex ? parse_hex(hex, data, sizeof(data)) : 0u;
    printf("%u %u\n", (unsigned)orchard_crc8_autosar(data, size), (unsigned)orchard_crc16_ccitt(data, size));
}

int main(void)
{
    static char line[LINE_MAX_CHARS];
    printf("VERSION %u %u %lu\n", ORCHARD_PROTOCOL_MAJOR, ORCHARD_PROTOCOL_MINOR,
           (unsigned long)ORCHARD_PROTOCOL_FINGERPRINT);
    while (fgets(line, sizeof(line), stdin) != NULL) {
        line[strcspn(line, "\r\n")] = '\0';
        switch (line[0]) {
        case 'E': cmd_encode(line + 1); break;
        case 'D': cmd_decode(line + 1); break;
        case 'S': cmd_stream(line + 1); break;
        case 'Q': cmd_sequence(line + 1); break;
        case 'C': cmd_crc(line + 1); break;
        default: printf("ERR command\n"); break;
        }
    }
    return 0;
}
