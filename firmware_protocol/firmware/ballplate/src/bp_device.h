/* ballplate device logic: frame receiver, state machine (boot/idle/armed/failsafe), watchdog,
 * clamping and slew limiting. simulated/device_core.py is a line-by-line Python port; the
 * test suite runs both on the same event traces and compares every output byte. */
#ifndef BP_DEVICE_H
#define BP_DEVICE_H

#include <stdint.h>

#include "bp_protocol.h"
#ifdef BP_TOUCH
#include "bp_touch.h"
#endif

#ifdef __cplusplus
extern "C" {
#endif

#define BP_FW_MAJOR 2
#define BP_FW_MINOR 0
#define BP_FW_PATCH 0
/* servo position written at boot, before any ARM told the device where level is */
#ifndef BP_BOOT_SERVO1_CDEG
#define BP_BOOT_SERVO1_CDEG 0
#endif
#ifndef BP_BOOT_SERVO2_CDEG
#define BP_BOOT_SERVO2_CDEG 0
#endif
#ifndef BP_BOOT_SERVO3_CDEG
#define BP_BOOT_SERVO3_CDEG 0
#endif
/* the longest time step the slew limiter integrates at once */
#define BP_MAX_TICK_US 50000u

typedef struct {
    uint8_t state;
    uint32_t boot_id;
    uint16_t capabilities;
    uint8_t hello_ok;          /* a HELLO with our major version arrived since boot */
    uint8_t version_mismatch;  /* the last HELLO asked for another major version */
    /* armed parameters */
    uint16_t watchdog_ms, slew_deg_per_s;
    int16_t min_cdeg[BP_SERVO_COUNT], max_cdeg[BP_SERVO_COUNT], level_cdeg[BP_SERVO_COUNT];
    /* servo output in 0.001 cdeg (fractional steps of the slew limiter accumulate) */
    int32_t out_mcdeg[BP_SERVO_COUNT];
    int16_t target_cdeg[BP_SERVO_COUNT];
    uint32_t last_feed_us, last_tick_us, last_telemetry_us;
    uint8_t tx_seq, last_setpoint_seq;
    uint32_t echo_host_time_us;
    uint16_t fault_bits;
    uint16_t rx_bad_frames, rejected_setpoints, watchdog_trips, rx_frames_ok;
    /* config */
    uint16_t telemetry_period_ms;
    uint8_t telemetry_on_setpoint;
    uint16_t level_slew_deg_per_s;
#ifdef BP_TOUCH
    bp_touch_t touch; /* the panel (built with BP_TOUCH: the TOUCH_PANEL capability) */
#endif
    /* receiver */
    uint8_t rx_buf[BP_MAX_ENCODED_LEN];
    uint8_t rx_len;
    uint8_t rx_discarding;
} bp_device_t;

void bp_device_init(bp_device_t *d, uint32_t boot_id, uint16_t capabilities);
/* one received byte; frames are handled when their delimiter arrives */
void bp_device_rx_byte(bp_device_t *d, uint8_t byte, uint32_t now_us);
/* call at least every millisecond: boot, watchdog, slew limiter, servo writes, telemetry */
void bp_device_tick(bp_device_t *d, uint32_t now_us);
/* servo output in 0.01 degree, as last written to the servos */
int16_t bp_device_output_cdeg(const bp_device_t *d, uint8_t channel);

#ifdef __cplusplus
}
#endif

#endif
