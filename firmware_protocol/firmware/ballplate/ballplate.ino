// ballplate reference firmware for an Arduino (Uno/Nano/Mega or any board with the Servo library).
//
// Wiring: servo 1 (plate tilt about x) signal on pin 9, servo 2 (tilt about y) on pin 10, servo
// power from a separate 5-6 V supply with its ground tied to the Arduino's ground. The host talks
// the ballplate protocol v1 (../../PROTOCOL.md) over the USB serial port.
//
// The protocol logic lives in src/ (plain C99, shared with the host unit tests); this file is the
// hardware interface only: time, UART and servo pulses.
#include <EEPROM.h>
#include <Servo.h>

extern "C" {
#include "src/bp_device.h"
#include "src/bp_hal.h"
}

// 250000 baud: 0 % clock error on a 16 MHz AVR (115200 has -3.5 %/+2.1 %).
static const unsigned long BAUD = 250000;
static const uint8_t SERVO_PINS[2] = {9, 10};
// Pulse width at the horn's centre and per 0.01 degree: a standard servo spans 1000-2000 us
// over about 90 degrees; measure yours (docs/hardware.md) and adjust.
static const int CENTRE_US[2] = {1500, 1500};
static const float US_PER_CDEG[2] = {1000.0f / 9000.0f, 1000.0f / 9000.0f};

static Servo servos[2];
static bp_device_t device;

extern "C" uint32_t bp_hal_micros(void) { return micros(); }

extern "C" void bp_hal_uart_write(const uint8_t *data, uint16_t len) { Serial.write(data, len); }

extern "C" void bp_hal_servo_write(uint8_t channel, int16_t cdeg)
{
    channel &= 1;
    servos[channel].writeMicroseconds(CENTRE_US[channel] + (int)(US_PER_CDEG[channel] * cdeg));
}

// A boot id that changes on every reset: a boot counter in EEPROM mixed with ADC noise.
static uint32_t make_boot_id()
{
    uint32_t counter;
    EEPROM.get(0, counter);
    counter += 1;
    EEPROM.put(0, counter);
    uint32_t noise = 0;
    for (uint8_t i = 0; i < 32; ++i)
        noise = (noise << 1) ^ (uint32_t)(analogRead(A0) & 1) ^ (noise >> 31);
    return (counter * 2654435761u) ^ noise ^ micros();
}

void setup()
{
    Serial.begin(BAUD);
    for (uint8_t ch = 0; ch < 2; ++ch)
        servos[ch].attach(SERVO_PINS[ch]);
    bp_device_init(&device, make_boot_id(), BP_CAP_TELEMETRY_ON_SETPOINT);
    // Start with a delimiter so a host that saw half a frame before the reset resynchronises.
    const uint8_t zero = 0;
    Serial.write(&zero, 1);
    bp_device_tick(&device, micros());
}

void loop()
{
    // Every received byte first (the newest set-point feeds the watchdog), then one tick.
    while (Serial.available() > 0)
        bp_device_rx_byte(&device, (uint8_t)Serial.read(), micros());
    bp_device_tick(&device, micros());
}
