/* The ballplate firmware's AVR port (ATmega328P or 168 at 16 MHz, plain avr-libc, no Arduino
 * core needed): interrupt-driven UART with bounded ring buffers, a millisecond timer, an EEPROM
 * boot counter and the two servo pulses from Timer1's hardware PWM on OC1A/OC1B (Arduino pins 9
 * and 10 on an Uno/Nano). ../../avr/main.c calls bp_avr_setup() once and bp_avr_poll() forever; the
 * Arduino sketch (../ballplate.ino) calls the same two from setup() and loop(). Compiled for an
 * AVR only (the host tests build the other files of this folder). */
#ifndef BP_AVR_H
#define BP_AVR_H

#ifdef __cplusplus
extern "C" {
#endif

void bp_avr_setup(void);
void bp_avr_poll(void);

#ifdef __cplusplus
}
#endif

#endif
