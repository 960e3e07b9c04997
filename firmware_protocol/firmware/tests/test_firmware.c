/* Host unit tests of the reference firmware: CRC, COBS, the shared wire vectors, a corruption fuzz
 * and the device state machine. Usage: test_firmware VECTORS_FILE. Exit status 0 = all passed. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bp_device.h"
#include "bp_hal.h"
#include "bp_protocol.h"
#include "bp_servo_pulse.h"
#include "bp_touch.h"

static int failures = 0;
#define CHECK(cond, ...)                                                 \
    do {                                                                 \
        if (!(cond)) {                                                   \
            ++failures;                                                  \
            fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__);        \
            fprintf(stderr, __VA_ARGS__);                                \
            fprintf(stderr, "\n");                                       \
        }                                                                \
    } while (0)

/* ---- host HAL: captures UART output and servo writes ---- */
static uint8_t tx_buf[4096];
static size_t tx_len;
static int16_t servo[BP_SERVO_COUNT];
uint32_t bp_hal_micros(void) { return 0; }
void bp_hal_uart_write(const uint8_t *data, uint16_t len)
{
    if (tx_len + len <= sizeof tx_buf) {
        memcpy(tx_buf + tx_len, data, len);
        tx_len += len;
    }
}
void bp_hal_servo_write(uint8_t channel, int16_t cdeg)
{
    if (channel < BP_SERVO_COUNT)
        servo[channel] = cdeg;
}

static size_t from_hex(const char *hex, uint8_t *out, size_t cap)
{
    size_t n = 0;
    if (strcmp(hex, "-") == 0)
        return 0;
    while (hex[0] && hex[1] && n < cap) {
        unsigned v;
        if (sscanf(hex, "%2x", &v) != 1)
            break;
        out[n++] = (uint8_t)v;
        hex += 2;
    }
    return n;
}

static const char *reason_name(bp_decode_result_t r)
{
    static const char *names[] = {"ok", "cobs", "short", "crc", "unknown_type", "length",
                                  "oversize"};
    return names[r];
}

/* "name=value,..." of a decoded message, in the Python dataclass field order */
static void format_fields(const bp_frame_t *f, char *s, size_t cap)
{
    const uint8_t *p = f->payload;
    switch (f->type) {
    case BP_MSG_HELLO: {
        bp_hello_t m;
        bp_unpack_hello(p, &m);
        snprintf(s, cap, "proto_major=%u,proto_minor=%u,nonce=%lu", m.proto_major,
                 m.proto_minor, (unsigned long)m.nonce);
        break;
    }
    case BP_MSG_ARM: {
        bp_arm_t m;
        bp_unpack_arm(p, &m);
        snprintf(s, cap,
                 "watchdog_ms=%u,slew_limit_deg_per_s=%u,servo1_min_cdeg=%d,servo1_max_cdeg=%d,"
                 "servo2_min_cdeg=%d,servo2_max_cdeg=%d,level1_cdeg=%d,level2_cdeg=%d,"
                 "boot_id=%lu",
                 m.watchdog_ms, m.slew_limit_deg_per_s, m.servo1_min_cdeg, m.servo1_max_cdeg,
                 m.servo2_min_cdeg, m.servo2_max_cdeg, m.level1_cdeg, m.level2_cdeg,
                 (unsigned long)m.boot_id);
#if BP_SERVO_COUNT == 3
        snprintf(s + strlen(s), cap - strlen(s),
                 ",servo3_min_cdeg=%d,servo3_max_cdeg=%d,level3_cdeg=%d", m.servo3_min_cdeg,
                 m.servo3_max_cdeg, m.level3_cdeg);
#endif
        break;
    }
    case BP_MSG_SETPOINT: {
        bp_setpoint_t m;
        bp_unpack_setpoint(p, &m);
        snprintf(s, cap, "servo1_cdeg=%d,servo2_cdeg=%d,host_time_us=%lu", m.servo1_cdeg,
                 m.servo2_cdeg, (unsigned long)m.host_time_us);
#if BP_SERVO_COUNT == 3
        snprintf(s + strlen(s), cap - strlen(s), ",servo3_cdeg=%d", m.servo3_cdeg);
#endif
        break;
    }
    case BP_MSG_DISARM: snprintf(s, cap, "-"); break;
    case BP_MSG_PING: {
        bp_ping_t m;
        bp_unpack_ping(p, &m);
        snprintf(s, cap, "host_time_us=%lu", (unsigned long)m.host_time_us);
        break;
    }
    case BP_MSG_GET_CONFIG: {
        bp_get_config_t m;
        bp_unpack_get_config(p, &m);
        snprintf(s, cap, "key=%u", m.key);
        break;
    }
    case BP_MSG_SET_CONFIG:
    case BP_MSG_CONFIG_VALUE: {
        bp_set_config_t m;
        bp_unpack_set_config(p, &m);
        snprintf(s, cap, "key=%u,value=%ld", m.key, (long)m.value);
        break;
    }
    case BP_MSG_HELLO_REPLY: {
        bp_hello_reply_t m;
        bp_unpack_hello_reply(p, &m);
        snprintf(s, cap,
                 "proto_major=%u,proto_minor=%u,fw_major=%u,fw_minor=%u,fw_patch=%u,"
                 "max_frame_len=%u,capabilities=%u,boot_id=%lu,nonce=%lu",
                 m.proto_major, m.proto_minor, m.fw_major, m.fw_minor, m.fw_patch,
                 m.max_frame_len, m.capabilities, (unsigned long)m.boot_id,
                 (unsigned long)m.nonce);
        if (f->payload_len == BP_LEN_HELLO_REPLY)
            snprintf(s + strlen(s), cap - strlen(s), ",servo_count=%u", m.servo_count);
        break;
    }
    case BP_MSG_TELEMETRY: {
        bp_telemetry_t m;
        bp_unpack_telemetry(p, &m);
        snprintf(s, cap,
                 "state=%u,last_seq=%u,fault_bits=%u,boot_id=%lu,echo_host_time_us=%lu,"
                 "device_time_us=%lu,servo1_cdeg=%d,servo2_cdeg=%d,rx_bad_frames=%u,"
                 "rejected_setpoints=%u,watchdog_trips=%u,rx_frames_ok=%u",
                 m.state, m.last_seq, m.fault_bits, (unsigned long)m.boot_id,
                 (unsigned long)m.echo_host_time_us, (unsigned long)m.device_time_us,
                 m.servo1_cdeg, m.servo2_cdeg, m.rx_bad_frames, m.rejected_setpoints,
                 m.watchdog_trips, m.rx_frames_ok);
#if BP_SERVO_COUNT == 3
        snprintf(s + strlen(s), cap - strlen(s), ",servo3_cdeg=%d", m.servo3_cdeg);
#endif
        break;
    }
    case BP_MSG_ACK: {
        bp_ack_t m;
        bp_unpack_ack(p, &m);
        snprintf(s, cap, "acked_type=%u,acked_seq=%u", m.acked_type, m.acked_seq);
        break;
    }
    case BP_MSG_NAK: {
        bp_nak_t m;
        bp_unpack_nak(p, &m);
        snprintf(s, cap, "acked_type=%u,acked_seq=%u,error=%u,state=%u", m.acked_type,
                 m.acked_seq, m.error, m.state);
        break;
    }
    case BP_MSG_PONG: {
        bp_pong_t m;
        bp_unpack_pong(p, &m);
        snprintf(s, cap, "echo_host_time_us=%lu,device_time_us=%lu",
                 (unsigned long)m.echo_host_time_us, (unsigned long)m.device_time_us);
        break;
    }
    case BP_MSG_TOUCH_SAMPLE: {
        bp_touch_sample_t m;
        bp_unpack_touch_sample(p, &m);
        snprintf(s, cap,
                 "device_time_us=%lu,sample_seq=%u,raw_x=%u,raw_y=%u,pressure=%u,"
                 "filtered_x=%u,filtered_y=%u,xy_offset_us=%u,flags=%u",
                 (unsigned long)m.device_time_us, m.sample_seq, m.raw_x, m.raw_y, m.pressure,
                 m.filtered_x, m.filtered_y, m.xy_offset_us, m.flags);
        break;
    }
    default: snprintf(s, cap, "?"); break;
    }
}

/* re-pack a decoded payload through the message struct; must give the same bytes */
static size_t repack(const bp_frame_t *f, uint8_t *out)
{
    const uint8_t *p = f->payload;
    switch (f->type) {
    case BP_MSG_HELLO: { bp_hello_t m; bp_unpack_hello(p, &m); return bp_pack_hello(&m, out); }
    case BP_MSG_ARM: { bp_arm_t m; bp_unpack_arm(p, &m); return bp_pack_arm(&m, out); }
    case BP_MSG_SETPOINT: {
        bp_setpoint_t m;
        bp_unpack_setpoint(p, &m);
        return bp_pack_setpoint(&m, out);
    }
    case BP_MSG_DISARM: return 0;
    case BP_MSG_PING: { bp_ping_t m; bp_unpack_ping(p, &m); return bp_pack_ping(&m, out); }
    case BP_MSG_GET_CONFIG: {
        bp_get_config_t m;
        bp_unpack_get_config(p, &m);
        return bp_pack_get_config(&m, out);
    }
    case BP_MSG_SET_CONFIG: {
        bp_set_config_t m;
        bp_unpack_set_config(p, &m);
        return bp_pack_set_config(&m, out);
    }
    case BP_MSG_HELLO_REPLY: {
        bp_hello_reply_t m;
        bp_unpack_hello_reply(p, &m);
        return bp_pack_hello_reply(&m, out);
    }
    case BP_MSG_TELEMETRY: {
        bp_telemetry_t m;
        bp_unpack_telemetry(p, &m);
        return bp_pack_telemetry(&m, out);
    }
    case BP_MSG_ACK: { bp_ack_t m; bp_unpack_ack(p, &m); return bp_pack_ack(&m, out); }
    case BP_MSG_NAK: { bp_nak_t m; bp_unpack_nak(p, &m); return bp_pack_nak(&m, out); }
    case BP_MSG_PONG: { bp_pong_t m; bp_unpack_pong(p, &m); return bp_pack_pong(&m, out); }
    case BP_MSG_CONFIG_VALUE: {
        bp_config_value_t m;
        bp_unpack_config_value(p, &m);
        return bp_pack_config_value(&m, out);
    }
    case BP_MSG_TOUCH_SAMPLE: {
        bp_touch_sample_t m;
        bp_unpack_touch_sample(p, &m);
        return bp_pack_touch_sample(&m, out);
    }
    default: return 0;
    }
}

#define MAX_VALID 64
static uint8_t valid_wire[MAX_VALID][BP_MAX_ENCODED_LEN + 1];
static size_t valid_len[MAX_VALID];
static int n_valid;

static void test_vectors(const char *path)
{
    static char line[4096];
    int n_lines = 0, n_other_length = 0;
    FILE *fp = fopen(path, "r");
    CHECK(fp != NULL, "cannot open %s", path);
    if (!fp)
        return;
    while (fgets(line, sizeof line, fp)) {
        char *kind = strtok(line, " \n");
        static uint8_t a[1024], b[1024], c[1024];
        if (!kind || kind[0] == '#')
            continue;
        ++n_lines;
        if (strcmp(kind, "crc") == 0) {
            char *data = strtok(NULL, " \n"), *crc = strtok(NULL, " \n");
            size_t n = from_hex(data, a, sizeof a);
            unsigned expect = (unsigned)strtoul(crc, NULL, 16);
            CHECK(bp_crc16(a, n) == expect, "crc of %s: got %04x want %04x", data,
                  bp_crc16(a, n), expect);
        } else if (strcmp(kind, "cobs") == 0) {
            char *raw = strtok(NULL, " \n"), *enc = strtok(NULL, " \n");
            size_t nr = from_hex(raw, a, sizeof a), ne = from_hex(enc, b, sizeof b), n;
            n = bp_cobs_encode(a, nr, c, sizeof c);
            CHECK(n == ne && memcmp(c, b, ne) == 0, "cobs encode of %.20s... differs", raw);
            n = bp_cobs_decode(b, ne, c, sizeof c);
            CHECK(n == nr && memcmp(c, a, nr) == 0, "cobs decode of %.20s... differs", enc);
        } else if (strcmp(kind, "valid") == 0) {
            char *name = strtok(NULL, " \n"), *type = strtok(NULL, " \n");
            char *seq = strtok(NULL, " \n"), *payload = strtok(NULL, " \n");
            char *wire = strtok(NULL, " \n"), *fields = strtok(NULL, " \n");
            size_t np = from_hex(payload, a, sizeof a), nw = from_hex(wire, b, sizeof b), n;
            bp_frame_t f;
            bp_decode_result_t r;
            char got[512];
            uint8_t t = (uint8_t)strtoul(type, NULL, 16), sq = (uint8_t)atoi(seq);
            if (bp_payload_len(t) != (int)np) {
                /* a frame of the other servo count, or a version-1 HELLO_REPLY: this build
                 * drops it as "length" (the build of the other count checks it) */
                r = bp_decode_frame(b, nw - 1, &f);
                CHECK(r == BP_DECODE_LENGTH, "%s: another length must be dropped as length",
                      name);
                ++n_other_length;
                continue;
            }
            n = bp_encode_frame(t, sq, a, np, c);
            CHECK(n == nw && memcmp(c, b, nw) == 0, "%s: encoded frame differs", name);
            r = bp_decode_frame(b, nw - 1, &f);
            CHECK(r == BP_DECODE_OK, "%s: decode failed (%s)", name, reason_name(r));
            if (r != BP_DECODE_OK)
                continue;
            CHECK(f.type == t && f.seq == sq && f.payload_len == np &&
                      memcmp(f.payload, a, np) == 0,
                  "%s: decoded type/seq/payload differ", name);
            n = repack(&f, c);
            CHECK(n == np && memcmp(c, a, np) == 0, "%s: unpack+pack differs", name);
            format_fields(&f, got, sizeof got);
            CHECK(strcmp(got, fields) == 0, "%s: fields\n  got  %s\n  want %s", name, got,
                  fields);
            if (n_valid < MAX_VALID) {
                memcpy(valid_wire[n_valid], b, nw);
                valid_len[n_valid++] = nw;
            }
        } else if (strcmp(kind, "corrupt") == 0) {
            char *name = strtok(NULL, " \n"), *reason = strtok(NULL, " \n");
            char *data = strtok(NULL, " \n");
            size_t n = from_hex(data, a, sizeof a);
            bp_frame_t f;
            bp_decode_result_t r = bp_decode_frame(a, n, &f);
            CHECK(strcmp(reason_name(r), reason) == 0, "%s: got %s want %s", name,
                  reason_name(r), reason);
        } else {
            CHECK(0, "unknown vector kind %s", kind);
        }
    }
    fclose(fp);
    CHECK(n_lines > 30 && n_valid > 10, "too few vectors read (%d lines)", n_lines);
    CHECK(n_other_length > 0 && n_other_length < n_valid,
          "%d vectors of another length: the file lacks either servo count", n_other_length);
    printf("%d valid vectors of %d servos checked, %d of another length dropped as such\n",
           n_valid, BP_SERVO_COUNT, n_other_length);
}

/* xorshift32: deterministic, no libc rand() differences between platforms */
static uint32_t rng = 0x9E3779B9u;
static uint32_t next_rand(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 17;
    rng ^= rng << 5;
    return rng;
}

/* corrupt the encoded bytes of valid frames (1-3 bit flips, a byte replaced, truncation):
 * a decode that succeeds must give back exactly the original frame */
static void test_fuzz(long iterations)
{
    long i, rejected = 0, false_accepts = 0;
    for (i = 0; i < iterations && n_valid > 0; ++i) {
        uint8_t buf[BP_MAX_ENCODED_LEN + 8];
        int k = (int)(next_rand() % (uint32_t)n_valid), flips, j;
        size_t len = valid_len[k] - 1;
        bp_frame_t f, orig;
        bp_decode_result_t r;
        memcpy(buf, valid_wire[k], len);
        switch (next_rand() % 3u) {
        case 0:
            flips = 1 + (int)(next_rand() % 3u);
            for (j = 0; j < flips; ++j)
                buf[next_rand() % len] ^= (uint8_t)(1u << (next_rand() % 8u));
            break;
        case 1:
            buf[next_rand() % len] = (uint8_t)next_rand();
            break;
        default:
            len = 1 + next_rand() % (uint32_t)(len - 1);
            break;
        }
        if (memcmp(buf, valid_wire[k], len) == 0 && len == valid_len[k] - 1)
            continue; /* the corruption was a no-op */
        r = bp_decode_frame(buf, len, &f);
        if (r != BP_DECODE_OK) {
            ++rejected;
            continue;
        }
        bp_decode_frame(valid_wire[k], valid_len[k] - 1, &orig);
        if (f.type != orig.type || f.seq != orig.seq || f.payload_len != orig.payload_len ||
            memcmp(f.payload, orig.payload, f.payload_len) != 0)
            ++false_accepts;
    }
    CHECK(false_accepts == 0, "%ld false accepts in %ld corrupted frames", false_accepts,
          iterations);
    CHECK(rejected > iterations / 2, "only %ld of %ld corrupted frames rejected", rejected,
          iterations);
    printf("fuzz: %ld corrupted frames, %ld rejected, %ld false accepts\n", iterations, rejected,
           false_accepts);
}

/* ---- device state machine ---- */
static bp_device_t dev;

static void feed(const uint8_t *wire, size_t n, uint32_t now)
{
    size_t i;
    for (i = 0; i < n; ++i)
        bp_device_rx_byte(&dev, wire[i], now);
}

static void send_msg(uint8_t type, const uint8_t *payload, size_t n, uint32_t now)
{
    static uint8_t seq;
    uint8_t wire[BP_MAX_ENCODED_LEN + 1];
    size_t len = bp_encode_frame(type, seq++, payload, n, wire);
    feed(wire, len, now);
}

/* decode the device output captured since the last call; returns the last frame of a type */
static int last_of_type(uint8_t type, bp_frame_t *out)
{
    size_t start = 0, i;
    int found = 0;
    for (i = 0; i < tx_len; ++i) {
        if (tx_buf[i] == 0) {
            bp_frame_t f;
            if (bp_decode_frame(tx_buf + start, i - start, &f) == BP_DECODE_OK &&
                f.type == type) {
                *out = f;
                found = 1;
            }
            start = i + 1;
        }
    }
    return found;
}

static void hello(uint8_t major, uint32_t now)
{
    uint8_t p[BP_LEN_HELLO];
    bp_hello_t h;
    h.proto_major = major;
    h.proto_minor = 0;
    h.nonce = 77;
    send_msg(BP_MSG_HELLO, p, bp_pack_hello(&h, p), now);
}

static void arm(uint16_t watchdog_ms, uint16_t slew, uint32_t boot_id, uint32_t now)
{
    uint8_t p[BP_LEN_ARM];
    bp_arm_t a;
    a.watchdog_ms = watchdog_ms;
    a.slew_limit_deg_per_s = slew;
    a.servo1_min_cdeg = -3000;
    a.servo1_max_cdeg = 3000;
    a.servo2_min_cdeg = -3000;
    a.servo2_max_cdeg = 3000;
    a.level1_cdeg = 100;
    a.level2_cdeg = -200;
    a.boot_id = boot_id;
    a.servo3_min_cdeg = -2000;
    a.servo3_max_cdeg = 2000;
    a.level3_cdeg = 300;
    send_msg(BP_MSG_ARM, p, bp_pack_arm(&a, p), now);
}

static void setpoint(int16_t s1, int16_t s2, uint32_t now)
{
    uint8_t p[BP_LEN_SETPOINT];
    bp_setpoint_t s;
    s.servo1_cdeg = s1;
    s.servo2_cdeg = s2;
    s.host_time_us = now + 5;
    s.servo3_cdeg = (int16_t)(s1 / 2);
    send_msg(BP_MSG_SETPOINT, p, bp_pack_setpoint(&s, p), now);
}

static void run_ticks(uint32_t *now, uint32_t until)
{
    while (*now < until) {
        *now += 1000;
        bp_device_tick(&dev, *now);
    }
}

static void test_device(void)
{
    uint32_t now = 1000;
    bp_frame_t f;
    bp_nak_t nak;
    bp_telemetry_t tel;
    bp_hello_reply_t hr;

    bp_device_init(&dev, 0xABCD1234u, 0);
    tx_len = 0;
    bp_device_tick(&dev, now);
    CHECK(dev.state == BP_STATE_IDLE, "boot -> idle on the first tick");
    CHECK(last_of_type(BP_MSG_HELLO_REPLY, &f), "boot announces itself with HELLO_REPLY");

    /* ARM before HELLO is refused */
    tx_len = 0;
    arm(100, 600, 0xABCD1234u, now);
    CHECK(last_of_type(BP_MSG_NAK, &f), "ARM before HELLO answered");
    bp_unpack_nak(f.payload, &nak);
    CHECK(nak.error == BP_ERR_NO_HELLO, "ARM before HELLO: NO_HELLO, got %u", nak.error);

    /* a major-version mismatch refuses to arm */
    tx_len = 0;
    hello(BP_PROTOCOL_MAJOR + 1, now);
    CHECK(last_of_type(BP_MSG_HELLO_REPLY, &f), "HELLO with another major is still answered");
    bp_unpack_hello_reply(f.payload, &hr);
    CHECK(hr.proto_major == BP_PROTOCOL_MAJOR && hr.nonce == 77 && hr.boot_id == 0xABCD1234u &&
              hr.servo_count == BP_SERVO_COUNT, "reply fields");
    {
        /* a version-1 host is answered in the 16-byte version-1 layout, so it can read the
         * version; this build drops that frame as "length", so look at the raw bytes */
        size_t before = tx_len;
        uint8_t raw[BP_MAX_FRAME_LEN];
        size_t n;
        hello(1, now);
        n = bp_cobs_decode(tx_buf + before + 0, tx_len - before - 1, raw, sizeof raw);
        CHECK(n == 4u + BP_LEN_HELLO_REPLY_V1 && raw[0] == BP_MSG_HELLO_REPLY &&
                  raw[2] == BP_PROTOCOL_MAJOR, "a major-1 HELLO gets the 16-byte reply (%u)",
              (unsigned)n);
    }
    arm(100, 600, 0xABCD1234u, now);
    CHECK(last_of_type(BP_MSG_NAK, &f), "ARM after mismatched HELLO answered");
    bp_unpack_nak(f.payload, &nak);
    CHECK(nak.error == BP_ERR_VERSION_MISMATCH, "VERSION_MISMATCH, got %u", nak.error);

    /* stale boot id */
    tx_len = 0;
    hello(BP_PROTOCOL_MAJOR, now);
    arm(100, 600, 0x1111u, now);
    CHECK(last_of_type(BP_MSG_NAK, &f), "stale boot id answered");
    bp_unpack_nak(f.payload, &nak);
    CHECK(nak.error == BP_ERR_STALE_BOOT_ID, "STALE_BOOT_ID, got %u", nak.error);

    /* set-points while idle are rejected and counted */
    setpoint(500, 500, now);
    CHECK(dev.rejected_setpoints == 1, "idle set-point rejected");

    /* arm, clamp, slew */
    tx_len = 0;
    arm(100, 600, 0xABCD1234u, now);
    CHECK(last_of_type(BP_MSG_ACK, &f) && dev.state == BP_STATE_ARMED, "ARM accepted");
    setpoint(5000, -1000, now);
    CHECK(dev.target_cdeg[0] == 3000 && dev.target_cdeg[1] == -1000, "set-point clamped");
    CHECK(last_of_type(BP_MSG_TELEMETRY, &f), "telemetry answers a set-point");
    bp_unpack_telemetry(f.payload, &tel);
    CHECK(tel.fault_bits & BP_FAULT_CLAMPED, "CLAMPED fault bit");
    CHECK(tel.echo_host_time_us == now + 5, "host time echoed");
    run_ticks(&now, now + 10000);
    /* 600 deg/s for 10 ms = 6 deg = 600 cdeg */
    CHECK(bp_device_output_cdeg(&dev, 0) == 600, "slew limited to 600 cdeg, got %d",
          bp_device_output_cdeg(&dev, 0));
    CHECK(servo[0] == 600 && servo[1] == -600, "servos written: %d %d", servo[0], servo[1]);
    CHECK(dev.fault_bits & BP_FAULT_SLEW_LIMITED, "SLEW_LIMITED while moving");

    /* keep feeding for 100 ms: stays armed, reaches target */
    {
        uint32_t end = now + 100000;
        while (now < end) {
            setpoint(3000, -1000, now);
            run_ticks(&now, now + 10000);
        }
    }
    CHECK(dev.state == BP_STATE_ARMED, "armed while fed");
    CHECK(bp_device_output_cdeg(&dev, 0) == 3000 && bp_device_output_cdeg(&dev, 1) == -1000,
          "target reached");

    /* stop feeding (the last set-point came 10 ms ago): failsafe after the 100 ms watchdog,
     * then the ramp to level at 90 deg/s starts in the same tick */
    run_ticks(&now, now + 90000);
    CHECK(dev.state == BP_STATE_ARMED, "not yet expired at exactly 100 ms");
    run_ticks(&now, now + 1000);
    CHECK(dev.state == BP_STATE_FAILSAFE, "failsafe after the watchdog expired");
    CHECK(dev.watchdog_trips == 1 && (dev.fault_bits & BP_FAULT_WATCHDOG), "trip counted");
    run_ticks(&now, now + 10000);
    CHECK(bp_device_output_cdeg(&dev, 0) == 3000 - 11 * 9, "level ramp at 90 deg/s, got %d",
          bp_device_output_cdeg(&dev, 0));
    setpoint(0, 0, now);
    CHECK(dev.rejected_setpoints == 2, "failsafe refuses set-points");
    run_ticks(&now, now + 1000000);
    CHECK(servo[0] == 100 && servo[1] == -200, "levelled: %d %d", servo[0], servo[1]);
    CHECK(dev.state == BP_STATE_FAILSAFE, "failsafe is latched");

    /* re-ARM clears the latch */
    tx_len = 0;
    arm(100, 600, 0xABCD1234u, now);
    CHECK(dev.state == BP_STATE_ARMED && !(dev.fault_bits & BP_FAULT_WATCHDOG), "re-armed");

    /* DISARM: idle, ramps to level */
    setpoint(-2000, 2000, now);
    run_ticks(&now, now + 50000);
    tx_len = 0;
    send_msg(BP_MSG_DISARM, NULL, 0, now);
    CHECK(last_of_type(BP_MSG_ACK, &f) && dev.state == BP_STATE_IDLE, "disarmed");
    run_ticks(&now, now + 1000000);
    CHECK(servo[0] == 100 && servo[1] == -200, "disarm levels: %d %d", servo[0], servo[1]);

    /* config */
    {
        uint8_t p[BP_LEN_SET_CONFIG];
        bp_set_config_t c;
        c.key = BP_CFG_TELEMETRY_PERIOD_MS;
        c.value = 2;
        tx_len = 0;
        send_msg(BP_MSG_SET_CONFIG, p, bp_pack_set_config(&c, p), now);
        CHECK(last_of_type(BP_MSG_NAK, &f), "period 2 ms refused");
        c.value = 50;
        tx_len = 0;
        send_msg(BP_MSG_SET_CONFIG, p, bp_pack_set_config(&c, p), now);
        CHECK(last_of_type(BP_MSG_CONFIG_VALUE, &f) && dev.telemetry_period_ms == 50,
              "period set");
    }

    /* garbage then a frame: the device resynchronises */
    {
        uint8_t junk[200];
        unsigned i, ok_before = dev.rx_frames_ok;
        for (i = 0; i < sizeof junk; ++i)
            junk[i] = (uint8_t)(next_rand() | 1u);
        feed(junk, sizeof junk, now);
        bp_device_rx_byte(&dev, 0, now);
        hello(BP_PROTOCOL_MAJOR, now);
        CHECK(dev.rx_frames_ok == ok_before + 1, "frame after garbage received");
        CHECK(dev.rx_bad_frames > 0, "garbage counted");
    }
}

/* the servo pulse mapping: 1500 us at the centre, 1000 us per 90 degrees, 0.5 us ticks */
static void test_servo_pulse(void)
{
    int16_t cdeg;
    CHECK(bp_servo_pulse_ticks(0, 0) == 3000, "centre: %u", bp_servo_pulse_ticks(0, 0));
    CHECK(bp_servo_pulse_ticks(1, 4500) == 4000, "+45 deg is 2000 us: %u",
          bp_servo_pulse_ticks(1, 4500));
    CHECK(bp_servo_pulse_ticks(0, -4500) == 2000, "-45 deg is 1000 us: %u",
          bp_servo_pulse_ticks(0, -4500));
    CHECK(bp_servo_pulse_ticks(0, 1000) == 3222, "10 deg: %u", bp_servo_pulse_ticks(0, 1000));
    CHECK(bp_servo_pulse_ticks(0, -1000) == 2778, "-10 deg: %u", bp_servo_pulse_ticks(0, -1000));
    CHECK(bp_servo_pulse_ticks(0, 32767) == BP_PULSE_MAX_TICKS, "clamped high");
    CHECK(bp_servo_pulse_ticks(0, -32768) == BP_PULSE_MIN_TICKS, "clamped low");
    for (cdeg = -9000; cdeg < 9000; ++cdeg) {
        /* monotonic, symmetric and within 0.6 tick (0.3 us) of the exact mapping: half a tick
         * of rounding plus the Q16 rounding of the slope (0.06 tick at 90 degrees) */
        double exact = 3000.0 + cdeg * 2.0 * 1000.0 / 9000.0;
        unsigned t = bp_servo_pulse_ticks(0, cdeg);
        CHECK(t <= bp_servo_pulse_ticks(0, (int16_t)(cdeg + 1)), "monotonic at %d", cdeg);
        CHECK(t + bp_servo_pulse_ticks(0, (int16_t)-cdeg) == 6000u, "symmetric at %d", cdeg);
        CHECK(t - exact <= 0.6 && exact - t <= 0.6, "%d cdeg: %u ticks, exact %.3f", cdeg,
              t, exact);
    }
}

int main(int argc, char **argv)
{
    static const uint8_t check[] = "123456789";
    CHECK(bp_crc16(check, 9) == 0x29B1u, "CRC check value: got %04x", bp_crc16(check, 9));
    if (argc < 2) {
        fprintf(stderr, "usage: %s VECTORS_FILE [FUZZ_ITERATIONS]\n", argv[0]);
        return 2;
    }
    test_servo_pulse();
    test_vectors(argv[1]);
    test_fuzz(argc > 2 ? atol(argv[2]) : 1000000L);
    test_device();
    if (failures) {
        fprintf(stderr, "%d check(s) failed\n", failures);
        return 1;
    }
    printf("all C checks passed\n");
    return 0;
}
