/* Runs the device logic on an event trace from stdin and prints what it did, one line per event,
 * so the test suite can compare it byte for byte with the Python port (device_core.py).
 *
 * Input lines:  "init <boot_id> <capabilities>", "rx <t_us> <hex>", "tick <t_us>".
 * Output lines: "<tx hex or -> <servo0 cdeg> <servo1 cdeg> [<servo2 cdeg>] <state>" (one
 * angle per servo of the build's BP_SERVO_COUNT). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bp_device.h"
#include "bp_hal.h"

static int16_t servo[BP_SERVO_COUNT];
static char tx_hex[8192];
static size_t tx_hex_len;

uint32_t bp_hal_micros(void) { return 0; }
void bp_hal_uart_write(const uint8_t *data, uint16_t len)
{
    uint16_t i;
    for (i = 0; i < len && tx_hex_len + 3 < sizeof tx_hex; ++i)
        tx_hex_len += (size_t)sprintf(tx_hex + tx_hex_len, "%02x", data[i]);
}
void bp_hal_servo_write(uint8_t channel, int16_t cdeg)
{
    if (channel < BP_SERVO_COUNT)
        servo[channel] = cdeg;
}

int main(void)
{
    static char line[8192];
    static bp_device_t dev;
    while (fgets(line, sizeof line, stdin)) {
        char *kind = strtok(line, " \n");
        if (!kind)
            continue;
        tx_hex_len = 0;
        tx_hex[0] = 0;
        if (strcmp(kind, "init") == 0) {
            uint32_t boot_id = (uint32_t)strtoul(strtok(NULL, " \n"), NULL, 10);
            uint16_t caps = (uint16_t)strtoul(strtok(NULL, " \n"), NULL, 10);
            bp_device_init(&dev, boot_id, caps);
            memset(servo, 0, sizeof servo);
        } else if (strcmp(kind, "rx") == 0) {
            uint32_t t = (uint32_t)strtoul(strtok(NULL, " \n"), NULL, 10);
            char *hex = strtok(NULL, " \n");
            while (hex && hex[0] && hex[1]) {
                unsigned v;
                sscanf(hex, "%2x", &v);
                bp_device_rx_byte(&dev, (uint8_t)v, t);
                hex += 2;
            }
        } else if (strcmp(kind, "tick") == 0) {
            bp_device_tick(&dev, (uint32_t)strtoul(strtok(NULL, " \n"), NULL, 10));
        }
        printf("%s", tx_hex_len ? tx_hex : "-");
        {
            unsigned ch;
            for (ch = 0; ch < BP_SERVO_COUNT; ++ch)
                printf(" %d", servo[ch]);
        }
        printf(" %u\n", dev.state);
    }
    return 0;
}
