/* 4-wire resistive touch panel: the reading's arithmetic, its schedule and the TOUCH_SAMPLE
 * message (protocol 2.1, PROTOCOL.md §4). Pure C99 with no hardware: bp_device.c calls it from
 * its tick, the port reads the ADC (bp_touch_avr.c on the ATmega328P; the host tests fake it),
 * and simulated/device_core.py's _touch_tick is its line-by-line Python port.
 *
 * One reading: drive X (X+ high, X- low), settle, convert Y+ (the X position); drive Y, settle,
 * convert X+ (the Y position); drive Y+ high and X- low, convert X+ (Z1) and Y- (Z2). The port
 * starts a reading with bp_hal_touch_start() when bp_touch_due() says so, and hands the four
 * values back through bp_hal_touch_poll() when its conversions are done. */
#ifndef BP_TOUCH_H
#define BP_TOUCH_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* the ADC's largest value (the ATmega328P's 10 bits) */
#ifndef BP_TOUCH_FULL_SCALE
#define BP_TOUCH_FULL_SCALE 1023u
#endif
/* pressure from which a reading counts as a touch: 1/16 of the full scale */
#define BP_TOUCH_PRESSURE_MIN ((BP_TOUCH_FULL_SCALE + 1u) >> 4)
#define BP_TOUCH_MAX_RATE_HZ 400u

enum { BP_TOUCH_FLAG_TOUCH = 1u << 0, BP_TOUCH_FLAG_FILTER_RESET = 1u << 1 };

typedef struct {
    uint32_t device_time_us;
    uint16_t sample_seq, raw_x, raw_y, pressure, filtered_x, filtered_y, xy_offset_us;
    uint8_t flags;
} bp_touch_sample_t;

/* what the port measured for one reading (ADC counts) */
typedef struct {
    uint32_t t_x_us;       /* device clock when X was converted */
    uint16_t x, y, z1, z2;
    uint16_t xy_offset_us; /* from the X conversion to the Y conversion */
} bp_touch_raw_t;

typedef struct {
    uint16_t rate_hz; /* 0: off */
    uint32_t next_us;
    uint16_t seq;
    uint16_t last_x, last_y;
    uint8_t was_touched;
} bp_touch_t;

void bp_touch_init(bp_touch_t *t);
/* a new rate (0..BP_TOUCH_MAX_RATE_HZ, checked by the caller); the first reading is due now */
void bp_touch_set_rate(bp_touch_t *t, uint16_t rate_hz, uint32_t now_us);
/* 1 when a reading is due at now_us (the next one is then scheduled), else 0 */
uint8_t bp_touch_due(bp_touch_t *t, uint32_t now_us);
/* full_scale - (z2 - z1), clipped to 0..full_scale */
uint16_t bp_touch_pressure(uint16_t z1, uint16_t z2);
/* one reading into its message: pressure, touch flag, the two-reading mean, the sequence */
void bp_touch_process(bp_touch_t *t, const bp_touch_raw_t *raw, bp_touch_sample_t *out);

size_t bp_pack_touch_sample(const bp_touch_sample_t *m, uint8_t *p);
void bp_unpack_touch_sample(const uint8_t *p, bp_touch_sample_t *m);

/* the port's half (only called when the device was built with a panel, BP_TOUCH) */
void bp_hal_touch_start(uint32_t now_us);
/* 1 and the values of the reading started last, once its conversions are done; else 0 */
uint8_t bp_hal_touch_poll(bp_touch_raw_t *raw);

#ifdef __cplusplus
}
#endif

#endif
