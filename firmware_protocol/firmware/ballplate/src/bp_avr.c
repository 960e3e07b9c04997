/* AVR hardware layer of the ballplate firmware (see bp_avr.h).
 *
 * Resources: USART0 (RX and UDRE interrupts), Timer2 (CTC at 1 kHz: the millisecond clock),
 * Timer1 (fast PWM, TOP = ICR1, prescaler 8: 0.5 us ticks, 20 ms frame; OC1A = PB1 = pin 9,
 * OC1B = PB2 = pin 10), EEPROM bytes 0..3 (boot counter), ADC0 (noise for the boot id) and
 * PB5 = pin 13, toggled once per main-loop pass so a scope (or the simulator) sees the loop
 * time. Datasheet: ATmega328P, sections 15 (Timer0), 16 (Timer1), 18 (Timer2), 20 (USART0).
 *
 * Three servos (BP_SERVO_COUNT 3): the millisecond clock moves to Timer0 (the same CTC at
 * 1 kHz), and servo 3's pulse comes from Timer2's compare output OC2B = PD3 = pin 3, at Timer2's
 * 0.5 us ticks (clk / 8), the resolution of the Timer1 channels. An 8-bit timer cannot hold a
 * 500-2500 us pulse, so Timer2 counts it in overflows of 128 us: Timer1's overflow (every 20 ms,
 * the frame start) starts Timer2 from 0 with OC2B set to rise on compare match at tick S; the
 * overflow interrupt counts 256-tick cycles and, in the cycle the pulse ends in, switches OC2B to
 * clear on compare match at the end tick. S is chosen so that the end tick's low byte is 192
 * (end = S + width), so both edges are the timer's own, exact to the tick whatever the interrupt
 * latency, as long as the overflow interrupt runs within 96 us (the UART interrupts take a few
 * us). Cost: one Timer1 and at most 21 Timer2 interrupts per 20 ms frame. */
#include "bp_avr.h"

#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <util/atomic.h>

#include "bp_device.h"
#include "bp_hal.h"
#include "bp_servo_pulse.h"

#ifndef F_CPU
#error "F_CPU must be defined (the Makefile passes -DF_CPU=16000000UL)"
#endif
#if F_CPU != 16000000UL
#error "the servo pulse ticks and the millisecond timer assume a 16 MHz clock"
#endif
#ifndef BP_BAUD
#define BP_BAUD BP_DEFAULT_BAUD
#endif
#define BAUD BP_BAUD
#define BAUD_TOL 2 /* percent: refuse to build a baud rate this clock cannot make */
#include <util/setbaud.h>

/* ---- UART: interrupt-driven, bounded ring buffers (sizes are powers of two) ---- */
#define RX_SIZE 64u  /* more than one whole frame (54 bytes) */
#define TX_SIZE 128u /* a TELEMETRY frame (34 bytes) and an answer queue behind it */

static volatile uint8_t rx_buf[RX_SIZE];
static volatile uint8_t rx_head, rx_tail;
static volatile uint16_t rx_overruns; /* bytes lost: ring full or a hardware overrun */
static volatile uint8_t tx_buf[TX_SIZE];
static volatile uint8_t tx_head, tx_tail;

ISR(USART_RX_vect)
{
    uint8_t status = UCSR0A;
    uint8_t byte = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1u) & (RX_SIZE - 1u));
    if ((status & _BV(DOR0)) || next == rx_tail) {
        ++rx_overruns; /* the frame loses a byte: its CRC drops it and the device resyncs */
        if (next == rx_tail)
            return;
    }
    rx_buf[rx_head] = byte;
    rx_head = next;
}

ISR(USART_UDRE_vect)
{
    if (tx_head == tx_tail) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (uint8_t)((tx_tail + 1u) & (TX_SIZE - 1u));
}

static void uart_init(void)
{
    UBRR0H = UBRRH_VALUE;
    UBRR0L = UBRRL_VALUE;
#if USE_2X
    UCSR0A = _BV(U2X0);
#else
    UCSR0A = 0;
#endif
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00); /* 8N1 */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

static int uart_read(uint8_t *byte)
{
    if (rx_head == rx_tail)
        return 0;
    *byte = rx_buf[rx_tail];
    rx_tail = (uint8_t)((rx_tail + 1u) & (RX_SIZE - 1u));
    return 1;
}

/* Queue a frame, or drop it whole when the ring lacks room: never wait. A host that asks for
 * more than the line carries (say, set-points at the full line rate with telemetry on each) loses
 * answers, which it retries or does not need (telemetry is latest-wins), instead of the device
 * blocking here while its receive ring overflows and set-points are lost. */
static volatile uint16_t tx_dropped_frames;

void bp_hal_uart_write(const uint8_t *data, uint16_t len)
{
    uint16_t i;
    uint8_t free_bytes = (uint8_t)((tx_tail - tx_head - 1u) & (TX_SIZE - 1u));
    if (len > free_bytes) {
        ++tx_dropped_frames;
        return;
    }
    for (i = 0; i < len; ++i) {
        tx_buf[tx_head] = data[i];
        tx_head = (uint8_t)((tx_head + 1u) & (TX_SIZE - 1u));
    }
    UCSR0B |= _BV(UDRIE0);
}

/* ---- the millisecond clock: CTC, 16 MHz / 64 / 250 = 1 kHz, 4 us per count; Timer2, or
 * Timer0 when Timer2 makes servo 3's pulse ---- */
#if BP_SERVO_COUNT == 3
#define CLOCK_TCNT TCNT0
#define CLOCK_TIFR TIFR0
#define CLOCK_OCF OCF0A
#define CLOCK_VECT TIMER0_COMPA_vect
#else
#define CLOCK_TCNT TCNT2
#define CLOCK_TIFR TIFR2
#define CLOCK_OCF OCF2A
#define CLOCK_VECT TIMER2_COMPA_vect
#endif
static volatile uint32_t ms_count;

ISR(CLOCK_VECT) { ++ms_count; }

static void clock_init(void)
{
#if BP_SERVO_COUNT == 3
    TCCR0A = _BV(WGM01);
    TCCR0B = _BV(CS01) | _BV(CS00); /* clk / 64 */
    OCR0A = 249;
    TIMSK0 = _BV(OCIE0A);
#else
    TCCR2A = _BV(WGM21);
    TCCR2B = _BV(CS22); /* clk / 64 */
    OCR2A = 249;
    TIMSK2 = _BV(OCIE2A);
#endif
}

static uint32_t millis_now(void)
{
    uint32_t ms;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { ms = ms_count; }
    return ms;
}

uint32_t bp_hal_micros(void)
{
    uint32_t ms;
    uint8_t count;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        ms = ms_count;
        count = CLOCK_TCNT;
        /* the counter wrapped after interrupts were disabled: that millisecond is not counted */
        if ((CLOCK_TIFR & _BV(CLOCK_OCF)) && count < 125)
            ++ms;
    }
    return ms * 1000u + (uint32_t)count * 4u;
}

/* ---- servo 3 (three-servo builds): Timer2 counts the pulse out on OC2B (see the top) ---- */
#if BP_SERVO_COUNT == 3
#define SERVO3_END_LOW 192u /* the end tick's low byte: 96 us for the overflow interrupt */
static volatile uint16_t servo3_ticks; /* the pulse width the next frame starts */
static uint16_t servo3_end;            /* the end tick of the pulse in flight */
static uint8_t servo3_cycle;           /* Timer2 overflows since the pulse's frame started */

ISR(TIMER1_OVF_vect)
{
    uint16_t width = servo3_ticks;
    uint8_t start = (uint8_t)(SERVO3_END_LOW - (uint8_t)width);
    if (start == 0) /* a compare at 0 right after the start is blocked (datasheet 18.7) */
        start = 1;
    TCCR2B = 0;
    TCNT2 = 0;
    servo3_end = (uint16_t)(start + width);
    servo3_cycle = 0;
    OCR2B = start;
    TCCR2A = _BV(COM2B1) | _BV(COM2B0); /* set OC2B on compare match: the rising edge */
    TIFR2 = _BV(TOV2) | _BV(OCF2B);
    TIMSK2 = _BV(TOIE2);
    TCCR2B = _BV(CS21); /* clk / 8: 0.5 us per tick */
}

ISR(TIMER2_OVF_vect)
{
    if (++servo3_cycle == (uint8_t)(servo3_end >> 8)) {
        /* the pulse ends in this cycle: clear OC2B at its end tick, then stop */
        OCR2B = (uint8_t)servo3_end;
        TCCR2A = _BV(COM2B1);
        TIFR2 = _BV(OCF2B);
        TIMSK2 = _BV(OCIE2B);
    }
}

ISR(TIMER2_COMPB_vect)
{
    TCCR2B = 0; /* the falling edge is out: Timer2 waits for the next frame */
    TIMSK2 = 0;
}
#endif

/* ---- servo pulses: Timer1 fast PWM (mode 14, TOP = ICR1), clear OC1A/OC1B on match ---- */
static void pwm_init(void)
{
    TCCR1B = 0;
    TCNT1 = 0;
    ICR1 = BP_PULSE_FRAME_TICKS - 1u;
    /* in fast PWM the output stays high for OCR1x + 1 ticks (datasheet 16.9.3) */
    OCR1A = bp_servo_pulse_ticks(0, BP_BOOT_SERVO1_CDEG) - 1u;
    OCR1B = bp_servo_pulse_ticks(1, BP_BOOT_SERVO2_CDEG) - 1u;
    TCCR1A = _BV(COM1A1) | _BV(COM1B1) | _BV(WGM11);
    TCCR1B = _BV(WGM13) | _BV(WGM12) | _BV(CS11); /* clk / 8: 0.5 us per tick */
    DDRB |= _BV(DDB1) | _BV(DDB2);
#if BP_SERVO_COUNT == 3
    servo3_ticks = bp_servo_pulse_ticks(2, BP_BOOT_SERVO3_CDEG);
    TIMSK1 = _BV(TOIE1);
    DDRD |= _BV(DDD3);
#endif
}

void bp_hal_servo_write(uint8_t channel, int16_t cdeg)
{
    uint16_t ticks = bp_servo_pulse_ticks(channel, cdeg);
    uint16_t ocr = ticks - 1u; /* in fast PWM OC1x is high for OCR1x + 1 ticks */
    /* OCR1x is double-buffered in PWM mode, and servo 3's width is read at the frame start:
     * the new width starts with the next 20 ms frame */
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
#if BP_SERVO_COUNT == 3
        if (channel == 2)
            servo3_ticks = ticks;
        else
#endif
        if (channel & 1u)
            OCR1B = ocr;
        else
            OCR1A = ocr;
    }
}

/* ---- boot id: a boot counter in EEPROM, mixed, with ADC noise and the clock ---- */
static uint32_t mix32(uint32_t x)
{
    /* the finaliser of MurmurHash3: consecutive counters give unrelated ids */
    x ^= x >> 16;
    x *= 0x85EBCA6Bu;
    x ^= x >> 13;
    x *= 0xC2B2AE35u;
    x ^= x >> 16;
    return x;
}

static uint32_t adc_noise(void)
{
    uint32_t noise = 0;
    uint8_t i;
    ADMUX = _BV(REFS0); /* AVcc reference, channel 0 (A0, left floating on the rig) */
    ADCSRA = _BV(ADEN) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);
    for (i = 0; i < 32; ++i) {
        ADCSRA |= _BV(ADSC);
        while (ADCSRA & _BV(ADSC)) {
        }
        noise = (noise << 1) ^ (uint32_t)(ADCL & 1u) ^ (noise >> 31);
        (void)ADCH;
    }
    ADCSRA = 0;
    return noise;
}

static uint32_t make_boot_id(void)
{
    uint32_t *const counter_addr = (uint32_t *)0;
    uint32_t counter = eeprom_read_dword(counter_addr) + 1u;
    uint32_t id;
    eeprom_update_dword(counter_addr, counter);
    id = mix32(counter * 0x9E3779B9u + 0x7F4A7C15u) ^ adc_noise() ^ bp_hal_micros();
    return id ? id : 1u; /* 0 would look like "no boot id" to a host */
}

/* ---- main loop ---- */
static bp_device_t device;
static uint32_t last_tick_ms;

void bp_avr_setup(void)
{
    cli();
    uart_init();
    clock_init();
    pwm_init();
    DDRB |= _BV(DDB5); /* the loop-time pin */
    set_sleep_mode(SLEEP_MODE_IDLE); /* timers and the USART run on while the CPU sleeps */
    sei();
    bp_device_init(&device, make_boot_id(), BP_CAP_TELEMETRY_ON_SETPOINT);
    {
        /* a delimiter first, so a host that saw half a frame before the reset resynchronises */
        const uint8_t zero = 0;
        bp_hal_uart_write(&zero, 1);
    }
    last_tick_ms = millis_now();
    bp_device_tick(&device, bp_hal_micros());
}

void bp_avr_poll(void)
{
    uint8_t byte;
    uint32_t ms;
    PORTB |= _BV(PORTB5); /* pin 13 high while the loop works: a scope shows the loop time */
    /* received bytes first (the newest set-point feeds the watchdog), then a tick once per
     * millisecond: the slew limiter integrates whole milliseconds as device_core.py does. A
     * burst of frames is drained a millisecond at a time, so ticks are never starved. */
    while (uart_read(&byte)) {
        bp_device_rx_byte(&device, byte, bp_hal_micros());
        if (byte == 0 && millis_now() != last_tick_ms)
            break;
    }
    ms = millis_now();
    if (ms != last_tick_ms) {
        last_tick_ms = ms;
        bp_device_tick(&device, bp_hal_micros());
    }
    PORTB &= (uint8_t)~_BV(PORTB5);
    /* Sleep until the next interrupt (a received byte, the next millisecond, a byte sent)
     * unless one came meanwhile; sei takes effect after the next instruction, so no interrupt
     * slips in between (avr-libc <avr/sleep.h>). */
    cli();
    if (rx_head == rx_tail && ms_count == last_tick_ms) {
        sleep_enable();
        sei();
        sleep_cpu();
        sleep_disable();
    }
    sei();
}
