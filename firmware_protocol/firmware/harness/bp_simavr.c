/* bp_simavr: the ballplate firmware ELF on a simulated ATmega328P (simavr), in real time.
 *
 * The simulated device (simulated/avr.py, `ballplate-device-sim --backend avr`) starts
 * this program with pipes on stdin and stdout and keeps the pty, the line faults and the plate
 * itself. This program only runs the MCU:
 *
 *   - it executes the firmware cycle by cycle and throttles it to the wall clock (simavr runs
 *     faster than real time), so the firmware's millisecond timer, its watchdog and its UART
 *     run at their real speed; when it cannot keep up it says by how much (the T record);
 *   - bytes from stdin go into the simulated USART0 receiver, which delivers them to the
 *     firmware at the baud rate the firmware programmed (simavr's receive pump), and every
 *     byte the firmware transmits comes out on stdout as it is written to UDR0;
 *   - it measures the servo pulses where a servo would: the OC1A/OC1B outputs of Timer1 (pins 9
 *     and 10) and, with -n 3, the OC2B output of Timer2 (pin 3, servo 3 of a three-servo build),
 *     from rising to falling edge, in CPU cycles (1/16 us), and reports each width that
 *     differs from the last one of that channel;
 *   - it watches PB5 (pin 13), which the firmware toggles once per main-loop pass, and reports
 *     the longest pass;
 *   - a reset holds the MCU in reset for a while and restarts it (SRAM and I/O registers are
 *     reset by the CPU, the EEPROM keeps its contents: the boot counter survives).
 *
 * Usage: bp_simavr [-m MCU] [-f HZ] [-n SERVOS] [-x] [-s SECONDS] [-e EEPROM_FILE] FIRMWARE.elf
 *   -n  servo channels to measure: 2 (default) or 3 (the firmware's BP_SERVO_COUNT)
 *   -x  measure mode: also report delimiter arrivals and OCR1A/OCR1B writes (D and O records)
 *   -s  free-run for this many simulated seconds without throttling, print the speed, exit
 *   -e  load the EEPROM from this file at start (if it exists) and save it there at exit
 *
 * Records, both ways: one type byte, one length byte, then that many payload bytes
 * (little-endian). In (stdin): 'U' bytes for the receiver; 'R' u32 hold_us: reset; 'Q' quit;
 * 'A' u16 x, u16 y, u16 z1, u16 z2: what a 4-wire touch panel on A2..A5 (bp_touch_avr.c) reads
 * from now on, in ADC counts of the 5 V reference: a conversion of A2 (YP) or A3 (XM) gets the
 * voltage the driven layer puts there (PORTC/DDRC say which is driven), 0 V with nothing driven.
 * Out (stdout): 'U' bytes the firmware sent; 'P' u8 channel, u32 width_cycles, u64 cycle;
 * 'N' u8 channel, u64 cycle (the pin stopped pulsing: no edge for 3 frames, or its pin driver is
 * off); 'E' u32 boot counter (EEPROM bytes 0..3, when it changes); 'B' u64 cycle (reset
 * released); 'T' u64 cycle, u64 wall_ns, u64 busy_ns, u64 slip_ns, u32 worst_loop_cycles,
 * u32 loop_passes, u64 worst_loop_end_cycle (every 250 ms; worst and passes since the previous
 * T), u64 loop_busy_cycles (all main-loop passes together since the start); 'D' u64 cycle (measure
 * mode: the end of the stop bit of a received 0x00 byte); 'O' u8 channel, u16 ocr, u64 cycle
 * (measure mode); 'X' u8 state (the CPU stopped or crashed; the program exits).
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "avr_adc.h"
#include "avr_eeprom.h"
#include "avr_ioport.h"
#include "avr_timer.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_irq.h"

/* ATmega328P data-space addresses (datasheet, register summary) */
#define REG_DDRB 0x24
#define REG_DDRD 0x2A
#define REG_OCR1AL 0x88
#define REG_OCR1BL 0x8A
#define REG_UCSR0A 0xC0
#define REG_UBRR0L 0xC4
#define REG_UBRR0H 0xC5

#define CHUNK_CYCLES 2000u         /* 125 us at 16 MHz between looks at the pipe and clock */
/* More than this behind the wall clock (the harness was not scheduled): let the simulated time
 * slip instead of racing to catch up. A real MCU never lags; while the simulation catches up,
 * every answer and every pulse would come that much late, which a control loop feels, whereas
 * a slip only makes the firmware's clock miss a few milliseconds (counted in slip_ns). */
#define MAX_LAG_NS 20000000ull
#define REPORT_NS 250000000ull
#define RX_QUEUE 8192u

static avr_t *avr;
static uint64_t freq_hz = 16000000u;
static int measure;
static int xoff;

/* ---- output records ---- */
static uint8_t out_buf[65536];
static size_t out_len;

static int out_fd = STDOUT_FILENO;

static void flush_out(void)
{
    size_t done = 0;
    while (done < out_len) {
        ssize_t n = write(out_fd, out_buf + done, out_len - done);
        if (n < 0) {
            if (errno == EINTR)
                continue;
            if (errno == EAGAIN) {
                struct pollfd p = {out_fd, POLLOUT, 0};
                poll(&p, 1, 10);
                continue;
            }
            exit(0); /* the reader is gone */
        }
        done += (size_t)n;
    }
    out_len = 0;
}

static void put_bytes(const void *p, size_t n)
{
    if (out_len + n > sizeof out_buf)
        flush_out();
    memcpy(out_buf + out_len, p, n);
    out_len += n;
}

static void record(uint8_t type, const void *payload, uint8_t len)
{
    uint8_t head[2] = {type, len};
    put_bytes(head, 2);
    put_bytes(payload, len);
}

static void put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static void put_u32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; ++i)
        p[i] = (uint8_t)(v >> (8 * i));
}
static void put_u64(uint8_t *p, uint64_t v)
{
    for (int i = 0; i < 8; ++i)
        p[i] = (uint8_t)(v >> (8 * i));
}

/* ---- UART: firmware output, and the receive queue in front of simavr's input FIFO ---- */
/* simavr hands over a transmitted byte when the firmware writes it to UDR0, i.e. when its
 * start bit begins; the host has it one byte time (10 bits) later, when its stop bit ends */
#define TX_QUEUE 1024u
static uint8_t tx_queue[TX_QUEUE];
static uint64_t tx_due[TX_QUEUE];
static size_t tx_head, tx_tail;
static uint64_t cycles_per_byte(void);

static void uart_out(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq, (void)param;
    if (tx_head - tx_tail == TX_QUEUE)
        return; /* cannot happen at any baud rate the firmware can run: 1024 bytes in flight */
    tx_queue[tx_head % TX_QUEUE] = (uint8_t)value;
    tx_due[tx_head % TX_QUEUE] = avr->cycle + cycles_per_byte();
    ++tx_head;
}

static void release_tx(void)
{
    uint8_t chunk[255];
    uint8_t n = 0;
    while (tx_tail != tx_head && tx_due[tx_tail % TX_QUEUE] <= avr->cycle) {
        chunk[n++] = tx_queue[tx_tail++ % TX_QUEUE];
        if (n == sizeof chunk) {
            record('U', chunk, n);
            n = 0;
        }
    }
    if (n)
        record('U', chunk, n);
}

static void uart_xoff(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq, (void)param;
    xoff = value != 0;
}

static void uart_xon(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq, (void)param;
    if (value)
        xoff = 0;
}

/* The receive line: bytes [rx_tail, rx_head) are still to come, one per byte time (10 bits at
 * the baud rate the firmware programmed). simavr's receiver raises RXC 11 bit times after a
 * byte enters it (it counts a parity bit even in 8N1) and then lets the firmware read two bytes
 * per byte time, so the harness paces the bytes itself: each one goes in at its start bit. */
static uint8_t rx_queue[RX_QUEUE];
static size_t rx_head, rx_tail;
static uint64_t next_rx_cycle;
static avr_irq_t *uart_in;

static uint64_t cycles_per_bit(void)
{
    uint32_t ubrr = avr->data[REG_UBRR0L] | ((uint32_t)(avr->data[REG_UBRR0H] & 0x0F) << 8);
    return (uint64_t)(ubrr + 1u) * ((avr->data[REG_UCSR0A] & 0x02) ? 8u : 16u);
}

static uint64_t cycles_per_byte(void) { return cycles_per_bit() * 10u; }

static int feed_armed;

/* a cycle timer, so that bytes arrive on time while the CPU sleeps */
static avr_cycle_count_t feed_uart(avr_t *a, avr_cycle_count_t when, void *param)
{
    uint8_t byte;
    (void)a, (void)param;
    if (rx_tail == rx_head) {
        feed_armed = 0;
        return 0;
    }
    if (xoff)
        return when + cycles_per_bit();
    byte = rx_queue[rx_tail % RX_QUEUE];
    ++rx_tail;
    next_rx_cycle = when + cycles_per_byte();
    if (measure && byte == 0) {
        uint8_t p[8];
        put_u64(p, when + cycles_per_bit() * 11u); /* RXC: the firmware can read it */
        record('D', p, 8);
    }
    avr_raise_irq(uart_in, byte);
    if (rx_tail == rx_head) {
        feed_armed = 0;
        return 0;
    }
    return next_rx_cycle;
}

static void arm_feed(void)
{
    if (feed_armed || rx_tail == rx_head)
        return;
    avr_cycle_timer_register(avr, next_rx_cycle > avr->cycle ? next_rx_cycle - avr->cycle : 1,
                             feed_uart, NULL);
    feed_armed = 1;
}

/* the firmware sleeps between interrupts; simavr would then sleep in real time on its own
 * clock, but this harness keeps the time itself, so a sleep only skips to the next event */
static void sleep_skip(avr_t *a, avr_cycle_count_t how_long)
{
    (void)a, (void)how_long;
}

/* ---- Timer1's double buffer ----
 * simavr 1.6 (sim_megax8.h) files WGM mode 14 (fast PWM, TOP = ICR1) under its phase-correct
 * kind, in which it never applies a write to OCR1A/OCR1B: the pulses would keep their boot width
 * for ever. The hardware buffers OCR1x in this mode and loads it at BOTTOM (datasheet 16.9.3),
 * so this harness does exactly that: at each BOTTOM (the rising edge of OC1x, raised by simavr
 * right before it schedules the compare match of the new frame) it loads the compare time of
 * the frame from the OCR1x register. */
static avr_timer_t *timer1;

static avr_timer_t *find_timer(char name)
{
    for (avr_io_t *io = avr->io_port; io; io = io->next)
        if (io->kind && strcmp(io->kind, "timer") == 0 && ((avr_timer_t *)io)->name == name)
            return (avr_timer_t *)io;
    return NULL;
}

static void load_ocr_at_bottom(int channel)
{
    uint8_t lo = (uint8_t)(channel ? REG_OCR1BL : REG_OCR1AL);
    uint16_t ocr = (uint16_t)(avr->data[lo] | (avr->data[lo + 1] << 8));
    if (timer1 && timer1->mode.kind == avr_timer_wgm_pwm && timer1->cs_div_value)
        timer1->comp[channel].comp_cycles = (uint64_t)timer1->cs_div_value * (ocr + 1u);
}

/* ---- servo pulses on OC1A / OC1B ---- */
typedef struct {
    uint8_t channel, ddr_reg, ddr_bit;
    uint8_t high;
    uint64_t rise, last_edge;
    uint32_t last_width;
    int reported_none;
} pulse_pin_t;

/* servo 1 and 2 on OC1A (PB1) and OC1B (PB2); servo 3 of a three-servo build on OC2B (PD3),
 * whose compare output Timer2 drives in normal mode (no double buffer to emulate) */
#define N_PINS 3
static pulse_pin_t pins[N_PINS] = {{0, REG_DDRB, 1, 0, 0, 0, 0, 1},
                                   {1, REG_DDRB, 2, 0, 0, 0, 0, 1},
                                   {2, REG_DDRD, 3, 0, 0, 0, 0, 1}};
static int n_pins = 2;

/* ---- Timer2's overflow in normal mode ----
 * simavr 1.6 (avr_timer.c, avr_timer_comp_on_tov) applies the PWM modes' overflow action to
 * every mode: with COM2B "set on compare match" it clears OC2B at each overflow, which the
 * hardware does only in PWM modes (datasheet 18.7.1: in normal mode the output changes on
 * compare matches only). Later simavr versions check the mode; this harness drops that edge. */
#define REG_TCCR2A 0xB0
#define REG_TCCR2B 0xB1

static int simavr_tov_quirk(const pulse_pin_t *p, int level)
{
    uint8_t a = avr->data[REG_TCCR2A], b = avr->data[REG_TCCR2B];
    int normal_mode = (a & 0x03u) == 0 && (b & 0x08u) == 0;
    int com_set = ((a >> 4) & 0x03u) == 0x03u;
    return p->channel == 2 && !level && normal_mode && com_set;
}

static void pulse_edge(avr_irq_t *irq, uint32_t value, void *param)
{
    pulse_pin_t *p = (pulse_pin_t *)param;
    int level = (value & 1u) != 0;
    (void)irq;
    if (!(avr->data[p->ddr_reg] & (1u << p->ddr_bit)))
        level = 0; /* the output driver is off: the servo sees nothing */
    if (simavr_tov_quirk(p, level))
        return;
    if (level == p->high)
        return;
    p->high = (uint8_t)level;
    p->last_edge = avr->cycle;
    if (level) {
        p->rise = avr->cycle;
        if (p->channel < 2)
            load_ocr_at_bottom(p->channel);
        return;
    }
    if (p->rise == 0)
        return;
    {
        uint32_t width = (uint32_t)(avr->cycle - p->rise);
        if (width != p->last_width || p->reported_none || measure) {
            uint8_t rec[13];
            rec[0] = p->channel;
            put_u32(rec + 1, width);
            put_u64(rec + 5, avr->cycle);
            record('P', rec, sizeof rec);
            p->last_width = width;
            p->reported_none = 0;
        }
    }
}

static void check_pulses_alive(void)
{
    /* three 20 ms frames without an edge: the servo gets no pulses */
    uint64_t quiet = freq_hz * 60u / 1000u;
    for (int i = 0; i < n_pins; ++i) {
        pulse_pin_t *p = &pins[i];
        if (!p->reported_none && avr->cycle - p->last_edge > quiet) {
            uint8_t rec[9];
            rec[0] = p->channel;
            put_u64(rec + 1, avr->cycle);
            record('N', rec, sizeof rec);
            p->reported_none = 1;
            p->last_width = 0;
        }
    }
}

/* ---- the main-loop pin (PB5): high while a pass of the main loop works, low asleep ---- */
static uint64_t loop_last_edge;
static uint32_t loop_worst, loop_passes;
static uint64_t loop_worst_at, loop_busy;
static int loop_level = -1;

static void loop_edge(avr_irq_t *irq, uint32_t value, void *param)
{
    int level = (value & 1u) != 0;
    (void)irq, (void)param;
    if (level == loop_level)
        return;
    loop_level = level;
    if (level) {
        loop_last_edge = avr->cycle;
        return;
    }
    if (loop_last_edge) {
        uint64_t d = avr->cycle - loop_last_edge;
        loop_busy += d;
        if (d > loop_worst) {
            loop_worst = (uint32_t)d;
            loop_worst_at = avr->cycle;
        }
        ++loop_passes;
    }
}

/* ---- EEPROM ---- */
static uint32_t last_counter = 0xFFFFFFFFu;
static int counter_known;

#define EEPROM_SIZE 1024u /* ATmega328P */

static uint8_t *eeprom_bytes(uint32_t *size)
{
    avr_eeprom_desc_t d = {.ee = NULL, .offset = 0, .size = EEPROM_SIZE};
    avr_ioctl(avr, AVR_IOCTL_EEPROM_GET, &d); /* simavr 1.6 returns -1 even when it worked */
    if (!d.ee)
        return NULL;
    *size = d.size;
    return d.ee;
}

static void check_counter(void)
{
    uint32_t size = 0, v;
    uint8_t *ee = eeprom_bytes(&size);
    if (!ee || size < 4)
        return;
    v = ee[0] | ((uint32_t)ee[1] << 8) | ((uint32_t)ee[2] << 16) | ((uint32_t)ee[3] << 24);
    if (!counter_known || v != last_counter) {
        uint8_t p[4];
        put_u32(p, v);
        record('E', p, 4);
        last_counter = v;
        counter_known = 1;
    }
}

static void eeprom_file(const char *path, int save)
{
    uint32_t size = 0;
    uint8_t *ee = eeprom_bytes(&size);
    FILE *f;
    if (!ee || !path)
        return;
    if (save) {
        char tmp[4096];
        snprintf(tmp, sizeof tmp, "%s.%d.tmp", path, (int)getpid());
        f = fopen(tmp, "wb");
        if (!f)
            return;
        if (fwrite(ee, 1, size, f) == size && fclose(f) == 0)
            rename(tmp, path);
        else
            unlink(tmp);
        return;
    }
    f = fopen(path, "rb");
    if (!f)
        return;
    if (fread(ee, 1, size, f) != size)
        memset(ee, 0xFF, size);
    fclose(f);
}

/* ---- OCR writes (measure mode) ---- */
static uint16_t ocr_seen[2];

static void check_ocr(void)
{
    for (int ch = 0; ch < 2; ++ch) {
        uint8_t lo = (uint8_t)(ch ? REG_OCR1BL : REG_OCR1AL);
        uint16_t v = (uint16_t)(avr->data[lo] | (avr->data[lo + 1] << 8));
        if (v != ocr_seen[ch]) {
            uint8_t rec[11];
            rec[0] = (uint8_t)ch;
            put_u16(rec + 1, v);
            put_u64(rec + 3, avr->cycle);
            record('O', rec, sizeof rec);
            ocr_seen[ch] = v;
        }
    }
}

/* ---- the touch panel on A2..A5 (bp_touch_avr.c) ---- */
#define REG_DDRC 0x27
#define REG_PORTC 0x28
#define PIN_YP (1u << 2)
#define PIN_XM (1u << 3)
#define PIN_XP (1u << 4)
#define PIN_YM (1u << 5)
static uint16_t panel[4]; /* x, y, z1, z2 counts */
static avr_irq_t *adc_in;

static void adc_trigger(struct avr_irq_t *irq, uint32_t value, void *param)
{
    avr_adc_mux_t mux;
    uint8_t ddr = avr->data[REG_DDRC], port = avr->data[REG_PORTC];
    uint8_t driven = ddr & (PIN_XP | PIN_XM | PIN_YP | PIN_YM), high = driven & port;
    uint16_t counts = 0;
    (void)irq;
    (void)param;
    memcpy(&mux, &value, sizeof mux < sizeof value ? sizeof mux : sizeof value);
    if (mux.kind != ADC_MUX_SINGLE || (mux.src != 2 && mux.src != 3))
        return;
    if (high == PIN_XP && driven == (PIN_XP | PIN_XM) && mux.src == 2)
        counts = panel[0]; /* X layer driven, read on YP */
    else if (high == PIN_YP && driven == (PIN_YP | PIN_YM) && mux.src == 3)
        counts = panel[1]; /* Y layer driven, read on XM */
    else if (high == PIN_YM && driven == (PIN_YM | PIN_XP))
        counts = mux.src == 3 ? panel[2] : panel[3]; /* Z1 on XM, Z2 on YP */
    avr_raise_irq(adc_in + mux.src, (uint32_t)((counts * 5000u + 511u) / 1023u));
}

/* ---- clock ---- */
static uint64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

/* ---- input records ---- */
static uint8_t in_buf[65536];
static size_t in_len;
static int quit;
static uint64_t reset_until_ns;

static void handle_input(void)
{
    ssize_t n = read(STDIN_FILENO, in_buf + in_len, sizeof in_buf - in_len);
    size_t pos = 0;
    if (n == 0) {
        quit = 1; /* the simulated device is gone */
        return;
    }
    if (n < 0)
        return;
    in_len += (size_t)n;
    while (in_len - pos >= 2 && in_len - pos >= 2u + in_buf[pos + 1]) {
        uint8_t type = in_buf[pos], len = in_buf[pos + 1];
        const uint8_t *p = in_buf + pos + 2;
        if (type == 'U') {
            for (uint8_t i = 0; i < len; ++i) {
                if (rx_head - rx_tail < RX_QUEUE) /* else: lost, as on an overrun line */
                    rx_queue[rx_head++ % RX_QUEUE] = p[i];
            }
        } else if (type == 'A' && len == 8) {
            for (int i = 0; i < 4; ++i)
                panel[i] = (uint16_t)(p[2 * i] | (p[2 * i + 1] << 8));
        } else if (type == 'R' && len == 4) {
            uint32_t hold_us = p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
                               ((uint32_t)p[3] << 24);
            reset_until_ns = now_ns() + (uint64_t)hold_us * 1000u;
            if (reset_until_ns == 0)
                reset_until_ns = 1;
        } else if (type == 'Q') {
            quit = 1;
        }
        pos += 2u + len;
    }
    memmove(in_buf, in_buf + pos, in_len - pos);
    in_len -= pos;
}

static void on_signal(int sig)
{
    (void)sig;
    quit = 1;
}

static void usage(void)
{
    fprintf(stderr, "usage: bp_simavr [-m MCU] [-f HZ] [-n SERVOS] [-x] [-s SECONDS] [-e EEPROM_FILE] "
                    "FIRMWARE.elf\n");
    exit(2);
}

int main(int argc, char **argv)
{
    const char *mcu = "atmega328p", *eeprom_path = NULL;
    double free_run_s = 0.0;
    elf_firmware_t fw;
    int opt;
    while ((opt = getopt(argc, argv, "m:f:n:xs:e:")) != -1) {
        switch (opt) {
        case 'm': mcu = optarg; break;
        case 'n':
            n_pins = atoi(optarg);
            if (n_pins != 2 && n_pins != 3)
                usage();
            break;
        case 'f': freq_hz = strtoull(optarg, NULL, 10); break;
        case 'x': measure = 1; break;
        case 's': free_run_s = atof(optarg); break;
        case 'e': eeprom_path = optarg; break;
        default: usage();
        }
    }
    if (optind != argc - 1 || freq_hz == 0)
        usage();
    /* simavr prints its messages on stdout: the records get a descriptor of their own */
    out_fd = dup(STDOUT_FILENO);
    dup2(STDERR_FILENO, STDOUT_FILENO);
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(argv[optind], &fw) != 0) {
        fprintf(stderr, "bp_simavr: cannot read the firmware ELF %s\n", argv[optind]);
        return 2;
    }
    snprintf(fw.mmcu, sizeof fw.mmcu, "%s", mcu);
    fw.frequency = (uint32_t)freq_hz;
    avr = avr_make_mcu_by_name(fw.mmcu);
    if (!avr) {
        fprintf(stderr, "bp_simavr: simavr does not know the MCU %s\n", mcu);
        return 2;
    }
    avr_init(avr);
    avr->log = LOG_ERROR;
    avr->sleep = sleep_skip;
    avr_load_firmware(avr, &fw);
    {
        uint32_t flags = 0; /* no usleep while polling, no console echo of the output */
        avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    }
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            uart_out, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                            uart_xoff, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                            uart_xon, NULL);
    /* the compare-output units themselves: simavr also drives the port pins from PORTB on every
     * PORTB write, which would cut pulses short that a real OC1x pin keeps */
    for (int ch = 0; ch < 2; ++ch)
        avr_irq_register_notify(
            avr_io_getirq(avr, AVR_IOCTL_TIMER_GETIRQ('1'), TIMER_IRQ_OUT_COMP + ch),
            pulse_edge, &pins[ch]);
    if (n_pins == 3)
        avr_irq_register_notify(
            avr_io_getirq(avr, AVR_IOCTL_TIMER_GETIRQ('2'), TIMER_IRQ_OUT_COMP + 1),
            pulse_edge, &pins[2]);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 5), loop_edge,
                            NULL);
    avr->vcc = avr->avcc = avr->aref = 5000; /* millivolts: the ADC's AVcc reference */
    adc_in = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_OUT_TRIGGER),
                            adc_trigger, NULL);
    timer1 = find_timer('1');
    if (!timer1)
        fprintf(stderr, "bp_simavr: no Timer1 in this simavr core; pulse widths will not follow "
                        "OCR1A/OCR1B\n");
    eeprom_file(eeprom_path, 0);
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    signal(SIGPIPE, SIG_IGN);
    fcntl(STDIN_FILENO, F_SETFL, fcntl(STDIN_FILENO, F_GETFL) | O_NONBLOCK);

    if (free_run_s > 0) {
        /* speed measurement: as fast as it goes, nothing throttled */
        uint64_t end = (uint64_t)(free_run_s * (double)freq_hz), t0 = now_ns(), t;
        while (avr->cycle < end && avr->state != cpu_Done && avr->state != cpu_Crashed)
            avr_run(avr);
        t = now_ns() - t0;
        dprintf(out_fd, "{\"sim_s\": %.3f, \"wall_s\": %.3f, \"speed_x_real_time\": %.2f, "
               "\"worst_loop_us\": %.2f, \"worst_loop_end_s\": %.6f, \"loop_passes\": %u}\n",
               (double)avr->cycle / (double)freq_hz, (double)t / 1e9,
               ((double)avr->cycle / (double)freq_hz) / ((double)t / 1e9),
               (double)loop_worst * 1e6 / (double)freq_hz,
               (double)loop_worst_at / (double)freq_hz, loop_passes);
        return 0;
    }

    uint64_t t_start = now_ns(), base_ns = t_start, base_cycle = avr->cycle;
    uint64_t busy_ns = 0, slip_ns = 0, next_report = t_start + REPORT_NS;
    while (!quit) {
        uint64_t t = now_ns();
        if (reset_until_ns) {
            /* held in reset: nothing runs, nothing is received */
            rx_tail = rx_head;
            if (t >= reset_until_ns) {
                reset_until_ns = 0;
                avr_reset(avr);
                for (int ch = 0; ch < n_pins; ++ch) {
                    pins[ch].high = 0;
                    pins[ch].rise = 0;
                }
                loop_last_edge = 0;
                loop_level = -1;
                xoff = 0;
                tx_tail = tx_head; /* what was on the wire when the reset came is cut off */
                feed_armed = 0;    /* avr_reset cancelled the cycle timers */
                base_ns = t;
                base_cycle = avr->cycle;
                {
                    uint8_t p[8];
                    put_u64(p, avr->cycle);
                    record('B', p, 8);
                }
            }
        } else {
            uint64_t target = base_cycle + (t - base_ns) * freq_hz / 1000000000ull;
            if (target > avr->cycle &&
                target - avr->cycle > MAX_LAG_NS * freq_hz / 1000000000ull) {
                /* too far behind: let the simulated time slip instead of racing to catch up */
                uint64_t behind = (target - avr->cycle) * 1000000000ull / freq_hz;
                slip_ns += behind;
                base_ns = t;
                base_cycle = avr->cycle;
                target = avr->cycle;
            }
            if (avr->cycle < target) {
                uint64_t stop = avr->cycle + CHUNK_CYCLES;
                uint64_t t_run = now_ns();
                if (stop > target)
                    stop = target;
                arm_feed();
                while (avr->cycle < stop) {
                    avr_run(avr);
                    if (measure)
                        check_ocr();
                }
                release_tx();
                if (avr->state == cpu_Done || avr->state == cpu_Crashed) {
                    uint8_t s = (uint8_t)avr->state;
                    record('X', &s, 1);
                    break;
                }
                busy_ns += now_ns() - t_run;
                check_pulses_alive();
                check_counter();
            }
        }
        t = now_ns();
        if (t >= next_report) {
            uint8_t p[56];
            put_u64(p, avr->cycle);
            put_u64(p + 8, t - t_start);
            put_u64(p + 16, busy_ns);
            put_u64(p + 24, slip_ns);
            put_u32(p + 32, loop_worst);
            put_u32(p + 36, loop_passes);
            put_u64(p + 40, loop_worst_at);
            put_u64(p + 48, loop_busy);
            record('T', p, sizeof p);
            loop_worst = 0;
            loop_passes = 0;
            next_report = t + REPORT_NS;
        }
        flush_out();
        {
            /* sleep until the simulated clock is due again, or input arrives */
            struct pollfd pfd = {STDIN_FILENO, POLLIN, 0};
            struct timespec wait = {0, 0};
            if (!reset_until_ns) {
                uint64_t due = base_ns + (avr->cycle - base_cycle) * 1000000000ull / freq_hz;
                if (due > t)
                    wait.tv_nsec = (long)(due - t < 1000000u ? due - t : 1000000u);
            } else {
                wait.tv_nsec = 1000000;
            }
            if (ppoll(&pfd, 1, &wait, NULL) > 0) {
                if (pfd.revents & POLLIN)
                    handle_input();
                else if (pfd.revents & (POLLHUP | POLLERR))
                    quit = 1;
            }
        }
    }
    eeprom_file(eeprom_path, 1);
    flush_out();
    return 0;
}
