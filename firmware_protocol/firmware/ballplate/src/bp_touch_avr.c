/* The touch panel's port on the ATmega328P (built with BP_TOUCH; see bp_touch.h).
 *
 * Wiring (docs/hardware.md, "A touch panel"): YP = A2 (ADC2) and XM = A3 (ADC3) are the two
 * sense lines, each with a 100 kOhm pull-down to GND; XP = A4 (PC4) and YM = A5 (PC5) are driven
 * only. One reading, in five steps, each conversion started in Timer0's compare-match interrupt
 * once the driven layer has settled (a timer-triggered conversion; started in the interrupt
 * rather than by the ADC's own auto trigger, which simavr does not model), its end handled in
 * the ADC interrupt:
 *
 *   step 0  X: XP high, XM low, YP/YM inputs   settle, convert YP  -> x
 *   step 1  Y: YP high, YM low, XP/XM inputs   settle, convert XM  -> y
 *   step 2  Z: XP low, YM high, XM/YP inputs   settle, convert XM  -> z1
 *   step 3  Z (same drive)                     convert YP          -> z2
 *   step 4  all inputs: done, bp_hal_touch_poll hands it over
 *
 * Resources: the ADC (after the boot id's noise; nothing else uses it), Timer0 (CTC, clk/64,
 * 4 us a count, its compare-match A interrupt: one per conversion, stopped in between). Timer1 (servo PWM, OC1A
 * and OC1B in hardware) and Timer2 (the millisecond clock) are not touched; the ADC interrupt
 * takes about 10 us every 0.3 ms during a reading and cannot shift a PWM edge, which the timer
 * hardware makes. ADC clock 16 MHz / 128 = 125 kHz: 13 ADC clocks, 104 us, a conversion. */
#ifdef BP_TOUCH

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "bp_hal.h"
#include "bp_protocol.h" /* BP_SERVO_COUNT */
#include "bp_touch.h"

#if BP_SERVO_COUNT == 3
/* the Makefile refuses TOUCH=1 with three servos; this catches a build that bypasses it */
#error "BP_TOUCH needs a two-servo build: with three servos Timer0 is the ms clock and Timer2 drives servo 3"
#endif

#define XP _BV(PC4)
#define YM _BV(PC5)
#define YP _BV(PC2)
#define XM _BV(PC3)
#define CH_YP 2u
#define CH_XM 3u
/* settling before a layer is sampled: 75 counts of 4 us; between Z1 and Z2: 8 counts */
#ifndef BP_TOUCH_SETTLE_COUNTS
#define BP_TOUCH_SETTLE_COUNTS 75u
#endif
#define BP_TOUCH_MUX_COUNTS 8u

static volatile uint8_t step = 4;     /* 4: idle */
static volatile uint8_t ready;        /* a finished reading waits in raw */
static volatile bp_touch_raw_t raw;
static uint32_t t_y_us;

static void drive(uint8_t high, uint8_t low, uint8_t channel)
{
    const uint8_t all = XP | YM | YP | XM;
    PORTC = (uint8_t)((PORTC & ~all) | high); /* inputs get no pull-up: the pull-downs decide */
    DDRC = (uint8_t)((DDRC & ~all) | high | low);
    ADMUX = (uint8_t)(_BV(REFS0) | channel);   /* AVcc reference, as the panel's supply */
}

static void arm_timer(uint8_t counts)
{
    TCCR0B = 0;
    TCNT0 = 0;
    OCR0A = counts;
    TIFR0 = _BV(OCF0A);
    TIMSK0 = _BV(OCIE0A);
    TCCR0B = _BV(CS01) | _BV(CS00); /* clk / 64 */
}

/* the layer has settled: stop the timer, convert */
ISR(TIMER0_COMPA_vect)
{
    TCCR0B = 0;
    TIMSK0 = 0;
    ADCSRA = (uint8_t)(ADCSRA | _BV(ADSC));
}

void bp_hal_touch_start(uint32_t now_us)
{
    (void)now_us;
    if (step != 4)
        return; /* the previous reading is still running: this slot is skipped */
    TCCR0A = _BV(WGM01); /* CTC */
    ADCSRA = _BV(ADEN) | _BV(ADIE) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);
    step = 0;
    drive(XP, XM, CH_YP);
    arm_timer(BP_TOUCH_SETTLE_COUNTS);
}

ISR(ADC_vect)
{
    uint16_t value = ADC;
    switch (step) {
    case 0:
        raw.x = value;
        raw.t_x_us = bp_hal_micros() - 104u; /* the sample was taken when the conversion began */
        drive(YP, YM, CH_XM);
        arm_timer(BP_TOUCH_SETTLE_COUNTS);
        break;
    case 1:
        raw.y = value;
        t_y_us = bp_hal_micros() - 104u;
        raw.xy_offset_us = (uint16_t)(t_y_us - raw.t_x_us);
        drive(YM, XP, CH_XM);
        arm_timer(BP_TOUCH_SETTLE_COUNTS);
        break;
    case 2:
        raw.z1 = value;
        ADMUX = (uint8_t)(_BV(REFS0) | CH_YP);
        arm_timer(BP_TOUCH_MUX_COUNTS);
        break;
    default:
        raw.z2 = value;
        ADCSRA = (uint8_t)(ADCSRA & ~_BV(ADIE));
        drive(0, 0, CH_YP); /* all inputs: no current through the panel between readings */
        ready = 1;
        step = 4;
        return;
    }
    ++step;
}

uint8_t bp_hal_touch_poll(bp_touch_raw_t *out)
{
    uint8_t got = 0;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        if (ready) {
            out->t_x_us = raw.t_x_us;
            out->x = raw.x;
            out->y = raw.y;
            out->z1 = raw.z1;
            out->z2 = raw.z2;
            out->xy_offset_us = raw.xy_offset_us;
            ready = 0;
            got = 1;
        }
    }
    return got;
}

#endif /* BP_TOUCH */
