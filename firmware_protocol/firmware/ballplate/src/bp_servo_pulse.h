/* Servo pulse mapping: horn angle (0.01 degree) -> pulse width, in timer ticks of 0.5 us.
 *
 * A hobby servo reads the width of a pulse repeated every 20 ms (50 Hz). The mapping is the
 * calibration's servo section (servo.pulse_centre_us, servo.pulse_us_per_deg): `make
 * CALIBRATION=rig.json` writes it into build/bp_servo_config.h; without one the standard servo
 * (1500 us at the centre, 1000 us per 90 degrees) is used. Portable C99, integer arithmetic only:
 * the same code runs on the AVR and in the host tests. */
#ifndef BP_SERVO_PULSE_H
#define BP_SERVO_PULSE_H

#include <stdint.h>

#ifdef BP_HAVE_SERVO_CONFIG
#include "bp_servo_config.h"
#endif

#ifdef __cplusplus
extern "C" {
#endif

/* Timer1 at F_CPU / 8 = 2 MHz on a 16 MHz AVR: one tick is 0.5 us */
#define BP_PULSE_TICKS_PER_US 2
/* 20 ms frame (50 Hz): TOP = 40000 - 1 ticks */
#define BP_PULSE_FRAME_TICKS 40000u

/* centre pulse in ticks and ticks per 0.01 degree in Q16 fixed point, per channel */
#ifndef BP_SERVO1_CENTRE_TICKS
#define BP_SERVO1_CENTRE_TICKS 3000     /* 1500 us */
#endif
#ifndef BP_SERVO2_CENTRE_TICKS
#define BP_SERVO2_CENTRE_TICKS 3000
#endif
#ifndef BP_SERVO1_TICKS_PER_CDEG_Q16
#define BP_SERVO1_TICKS_PER_CDEG_Q16 14564  /* 2 ticks/us * 1000 us / 9000 cdeg * 65536 */
#endif
#ifndef BP_SERVO2_TICKS_PER_CDEG_Q16
#define BP_SERVO2_TICKS_PER_CDEG_Q16 14564
#endif
#ifndef BP_SERVO3_CENTRE_TICKS
#define BP_SERVO3_CENTRE_TICKS 3000
#endif
#ifndef BP_SERVO3_TICKS_PER_CDEG_Q16
#define BP_SERVO3_TICKS_PER_CDEG_Q16 14564
#endif
/* the widest pulse range any hobby servo accepts; wider pulses are clamped */
#define BP_PULSE_MIN_TICKS 1000u        /* 500 us */
#define BP_PULSE_MAX_TICKS 5000u        /* 2500 us */

/* pulse width in ticks for a horn angle of channel 0, 1 or 2, rounded to the nearest tick and
 * clamped to [BP_PULSE_MIN_TICKS, BP_PULSE_MAX_TICKS] */
uint16_t bp_servo_pulse_ticks(uint8_t channel, int16_t cdeg);

#ifdef __cplusplus
}
#endif

#endif
