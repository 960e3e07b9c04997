/* The device logic built with BP_TOUCH on a host, its panel faked: the Python port's test
 * (tests/firmware_protocol/test_touch_firmware.py) feeds it a script on stdin and compares
 * every byte it writes with simulated/device_core.py's on the same script.
 *
 * Script lines:  rx <device us> <hex bytes>    received bytes
 *                tick <device us>              one tick
 *                reading <x> <y> <z1> <z2> <xy_offset_us>   what the next reading gives
 * Output: the hex of everything the device wrote, one line per call of bp_hal_uart_write. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bp_device.h"
#include "bp_hal.h"
#include "bp_touch.h"

static bp_touch_raw_t queue[64];
static unsigned n_queued, next_reading;
static int started;
static bp_touch_raw_t current;

uint32_t bp_hal_micros(void) { return 0; }
void bp_hal_servo_write(uint8_t channel, int16_t cdeg) { (void)channel; (void)cdeg; }
void bp_hal_uart_write(const uint8_t *data, uint16_t len)
{
    uint16_t i;
    for (i = 0; i < len; ++i)
        printf("%02x", data[i]);
    printf("\n");
}

/* the fake panel finishes a reading at once, as device_core.py reads it in the same tick */
void bp_hal_touch_start(uint32_t now_us)
{
    current = next_reading < n_queued ? queue[next_reading++] : queue[0];
    current.t_x_us = now_us;
    started = 1;
}

uint8_t bp_hal_touch_poll(bp_touch_raw_t *raw)
{
    if (!started)
        return 0;
    *raw = current;
    started = 0;
    return 1;
}

int main(void)
{
    static bp_device_t d;
    char line[512];
    bp_device_init(&d, 7u, BP_CAP_TELEMETRY_ON_SETPOINT);
    while (fgets(line, sizeof line, stdin)) {
        char *kind = strtok(line, " \n");
        if (!kind)
            continue;
        if (strcmp(kind, "tick") == 0) {
            bp_device_tick(&d, (uint32_t)strtoul(strtok(NULL, " \n"), NULL, 10));
        } else if (strcmp(kind, "rx") == 0) {
            uint32_t t = (uint32_t)strtoul(strtok(NULL, " \n"), NULL, 10);
            const char *hex = strtok(NULL, " \n");
            while (hex && hex[0] && hex[1]) {
                unsigned v;
                if (sscanf(hex, "%2x", &v) != 1)
                    break;
                bp_device_rx_byte(&d, (uint8_t)v, t);
                hex += 2;
            }
        } else if (strcmp(kind, "reading") == 0 && n_queued < 64) {
            bp_touch_raw_t *r = &queue[n_queued++];
            r->x = (uint16_t)atoi(strtok(NULL, " \n"));
            r->y = (uint16_t)atoi(strtok(NULL, " \n"));
            r->z1 = (uint16_t)atoi(strtok(NULL, " \n"));
            r->z2 = (uint16_t)atoi(strtok(NULL, " \n"));
            r->xy_offset_us = (uint16_t)atoi(strtok(NULL, " \n"));
        }
    }
    return 0;
}
