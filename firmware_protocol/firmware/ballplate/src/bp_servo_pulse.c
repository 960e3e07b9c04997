/* Servo pulse mapping (see bp_servo_pulse.h). */
#include "bp_servo_pulse.h"

uint16_t bp_servo_pulse_ticks(uint8_t channel, int16_t cdeg)
{
    int32_t centre = channel == 0 ? BP_SERVO1_CENTRE_TICKS
                     : channel == 1 ? BP_SERVO2_CENTRE_TICKS : BP_SERVO3_CENTRE_TICKS;
    int32_t k = channel == 0 ? BP_SERVO1_TICKS_PER_CDEG_Q16
                : channel == 1 ? BP_SERVO2_TICKS_PER_CDEG_Q16 : BP_SERVO3_TICKS_PER_CDEG_Q16;
    /* |cdeg| <= 32768 and |k| < 2^16 keep the product inside 32 bits; rounding half away from
     * zero without shifting a negative number (implementation-defined in C99) */
    int32_t q = (int32_t)cdeg * k;
    int32_t offset = q >= 0 ? (q + 32768) / 65536 : -((-q + 32768) / 65536);
    int32_t ticks = centre + offset;
    if (ticks < (int32_t)BP_PULSE_MIN_TICKS)
        ticks = BP_PULSE_MIN_TICKS;
    if (ticks > (int32_t)BP_PULSE_MAX_TICKS)
        ticks = BP_PULSE_MAX_TICKS;
    return (uint16_t)ticks;
}
