/* The hardware the device logic needs: a UART to write to and two servos. Time is passed into
 * bp_device_rx_byte / bp_device_tick by the caller (the sketch reads bp_hal_micros()), so the
 * logic itself is testable on a host. Each port (Arduino sketch, host tests) defines these. */
#ifndef BP_HAL_H
#define BP_HAL_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* free-running microsecond clock, wraps at 2^32 */
uint32_t bp_hal_micros(void);
/* queue bytes for the UART; must not block for longer than the bytes take on the wire */
void bp_hal_uart_write(const uint8_t *data, uint16_t len);
/* drive servo channel 0 .. BP_SERVO_COUNT - 1 to a horn angle relative to its centre, in 0.01 degree */
void bp_hal_servo_write(uint8_t channel, int16_t cdeg);

#ifdef __cplusplus
}
#endif

#endif
