// ballplate reference firmware as an Arduino sketch (Uno/Nano, ATmega328P at 16 MHz).
//
// Wiring: servo 1 (plate tilt about x) signal on pin 9 (OC1A), servo 2 (tilt about y) on pin 10
// (OC1B), servo power from a separate 5-6 V supply with its ground tied to the Arduino's ground.
// Three servos (a firmware built with `make RIG=moab`): servo 3 on pin 3 (OC2B).
// The host talks the ballplate protocol v2 (../../PROTOCOL.md) over the USB serial port at
// 250000 baud (BP_DEFAULT_BAUD).
//
// Everything lives in src/ (plain C99): the protocol and device logic shared with the host unit
// tests, and the AVR hardware layer (src/bp_avr.c: interrupt-driven UART, Timer2 millisecond
// clock, Timer1 hardware PWM for the servo pulses, EEPROM boot counter). No Arduino library is
// used (no Servo, no Serial); the same code builds without the Arduino core:
// `make -C firmware_protocol/firmware` (docs/hardware.md).
extern "C" {
#include "src/bp_avr.h"
}

void setup() { bp_avr_setup(); }

void loop() { bp_avr_poll(); }
