/* ballplate device logic (see bp_device.h). Keep in step with simulated/device_core.py. */
#include "bp_device.h"

#include "bp_hal.h"

static int16_t out_cdeg(int32_t mcdeg)
{
    return (int16_t)(mcdeg / 1000); /* C99 division truncates towards zero */
}

int16_t bp_device_output_cdeg(const bp_device_t *d, uint8_t channel)
{
    return out_cdeg(d->out_mcdeg[channel < BP_SERVO_COUNT ? channel : 0]);
}

void bp_device_init(bp_device_t *d, uint32_t boot_id, uint16_t capabilities)
{
    uint8_t *p = (uint8_t *)d;
    unsigned i;
    for (i = 0; i < sizeof *d; ++i)
        p[i] = 0;
    d->state = BP_STATE_BOOT;
    d->boot_id = boot_id;
    d->capabilities = capabilities;
    d->level_cdeg[0] = BP_BOOT_SERVO1_CDEG;
    d->level_cdeg[1] = BP_BOOT_SERVO2_CDEG;
    d->target_cdeg[0] = BP_BOOT_SERVO1_CDEG;
    d->target_cdeg[1] = BP_BOOT_SERVO2_CDEG;
    d->out_mcdeg[0] = (int32_t)BP_BOOT_SERVO1_CDEG * 1000;
    d->out_mcdeg[1] = (int32_t)BP_BOOT_SERVO2_CDEG * 1000;
#if BP_SERVO_COUNT == 3
    d->level_cdeg[2] = BP_BOOT_SERVO3_CDEG;
    d->target_cdeg[2] = BP_BOOT_SERVO3_CDEG;
    d->out_mcdeg[2] = (int32_t)BP_BOOT_SERVO3_CDEG * 1000;
#endif
    d->telemetry_period_ms = 20;
    d->telemetry_on_setpoint = 1;
    d->level_slew_deg_per_s = 90;
#ifdef BP_TOUCH
    bp_touch_init(&d->touch);
    d->capabilities = (uint16_t)(d->capabilities | BP_CAP_TOUCH_PANEL);
#endif
}

static void send(bp_device_t *d, uint8_t type, const uint8_t *payload, size_t len)
{
    uint8_t wire[BP_MAX_ENCODED_LEN + 1];
    size_t n = bp_encode_frame(type, d->tx_seq, payload, len, wire);
    d->tx_seq = (uint8_t)(d->tx_seq + 1u);
    if (n)
        bp_hal_uart_write(wire, (uint16_t)n);
}

/* v1_layout: answer in the 16-byte layout of version 1 (to a HELLO of major 1), so that an old
 * host can read this device's version and report the mismatch (PROTOCOL.md section 4) */
static void send_hello_reply(bp_device_t *d, uint32_t nonce, uint8_t v1_layout)
{
    bp_hello_reply_t m;
    uint8_t p[BP_LEN_HELLO_REPLY];
    m.proto_major = BP_PROTOCOL_MAJOR;
    m.proto_minor = BP_PROTOCOL_MINOR;
    m.fw_major = BP_FW_MAJOR;
    m.fw_minor = BP_FW_MINOR;
    m.fw_patch = BP_FW_PATCH;
    m.max_frame_len = BP_MAX_FRAME_LEN;
    m.capabilities = d->capabilities;
    m.boot_id = d->boot_id;
    m.nonce = nonce;
    m.servo_count = BP_SERVO_COUNT;
    bp_pack_hello_reply(&m, p);
    send(d, BP_MSG_HELLO_REPLY, p, v1_layout ? BP_LEN_HELLO_REPLY_V1 : BP_LEN_HELLO_REPLY);
}

static void send_telemetry(bp_device_t *d, uint32_t now_us)
{
    bp_telemetry_t m;
    uint8_t p[BP_LEN_TELEMETRY];
    m.state = d->state;
    m.last_seq = d->last_setpoint_seq;
    m.fault_bits = d->fault_bits;
    m.boot_id = d->boot_id;
    m.echo_host_time_us = d->echo_host_time_us;
    m.device_time_us = now_us;
    m.servo1_cdeg = out_cdeg(d->out_mcdeg[0]);
    m.servo2_cdeg = out_cdeg(d->out_mcdeg[1]);
#if BP_SERVO_COUNT == 3
    m.servo3_cdeg = out_cdeg(d->out_mcdeg[2]);
#endif
    m.rx_bad_frames = d->rx_bad_frames;
    m.rejected_setpoints = d->rejected_setpoints;
    m.watchdog_trips = d->watchdog_trips;
    m.rx_frames_ok = d->rx_frames_ok;
    send(d, BP_MSG_TELEMETRY, p, bp_pack_telemetry(&m, p));
    d->fault_bits = (uint16_t)(d->fault_bits & ~BP_FAULT_RX_ERROR);
    d->last_telemetry_us = now_us;
}

static void send_ack(bp_device_t *d, uint8_t type, uint8_t seq)
{
    bp_ack_t m;
    uint8_t p[BP_LEN_ACK];
    m.acked_type = type;
    m.acked_seq = seq;
    send(d, BP_MSG_ACK, p, bp_pack_ack(&m, p));
}

static void send_nak(bp_device_t *d, uint8_t type, uint8_t seq, uint8_t error)
{
    bp_nak_t m;
    uint8_t p[BP_LEN_NAK];
    m.acked_type = type;
    m.acked_seq = seq;
    m.error = error;
    m.state = d->state;
    send(d, BP_MSG_NAK, p, bp_pack_nak(&m, p));
}

static void send_config_value(bp_device_t *d, uint8_t key, int32_t value)
{
    bp_config_value_t m;
    uint8_t p[BP_LEN_CONFIG_VALUE];
    m.key = key;
    m.value = value;
    send(d, BP_MSG_CONFIG_VALUE, p, bp_pack_config_value(&m, p));
}

static int16_t clamp16(int16_t v, int16_t lo, int16_t hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

static void set_target_level(bp_device_t *d)
{
    unsigned ch;
    for (ch = 0; ch < BP_SERVO_COUNT; ++ch)
        d->target_cdeg[ch] = d->level_cdeg[ch];
}

/* failsafe as soon as the watchdog has expired; returns 1 if it did now */
static int check_watchdog(bp_device_t *d, uint32_t now_us)
{
    if (d->state == BP_STATE_ARMED &&
        (uint32_t)(now_us - d->last_feed_us) > (uint32_t)d->watchdog_ms * 1000u) {
        d->state = BP_STATE_FAILSAFE;
        d->fault_bits = (uint16_t)(d->fault_bits | BP_FAULT_WATCHDOG);
        d->watchdog_trips = (uint16_t)(d->watchdog_trips + 1u);
        set_target_level(d);
        return 1;
    }
    return 0;
}

/* one servo's ARM limits: within ±90°, min below max, level inside */
static int servo_args_ok(int16_t lo, int16_t hi, int16_t level)
{
    return lo >= -9000 && hi <= 9000 && lo < hi && level >= lo && level <= hi;
}

static int arm_args_ok(const bp_arm_t *a)
{
    if (a->watchdog_ms < 10 || a->watchdog_ms > 5000 || a->slew_limit_deg_per_s < 1)
        return 0;
    if (!servo_args_ok(a->servo1_min_cdeg, a->servo1_max_cdeg, a->level1_cdeg))
        return 0;
#if BP_SERVO_COUNT == 3
    if (!servo_args_ok(a->servo3_min_cdeg, a->servo3_max_cdeg, a->level3_cdeg))
        return 0;
#endif
    return servo_args_ok(a->servo2_min_cdeg, a->servo2_max_cdeg, a->level2_cdeg);
}

static void handle_arm(bp_device_t *d, const bp_frame_t *f, uint32_t now_us)
{
    bp_arm_t a;
    unsigned ch;
    bp_unpack_arm(f->payload, &a);
    if (d->version_mismatch) {
        send_nak(d, f->type, f->seq, BP_ERR_VERSION_MISMATCH);
        return;
    }
    if (!d->hello_ok) {
        send_nak(d, f->type, f->seq, BP_ERR_NO_HELLO);
        return;
    }
    if (a.boot_id != d->boot_id) {
        send_nak(d, f->type, f->seq, BP_ERR_STALE_BOOT_ID);
        return;
    }
    if (!arm_args_ok(&a)) {
        send_nak(d, f->type, f->seq, BP_ERR_BAD_ARGUMENT);
        return;
    }
    d->watchdog_ms = a.watchdog_ms;
    d->slew_deg_per_s = a.slew_limit_deg_per_s;
    d->min_cdeg[0] = a.servo1_min_cdeg;
    d->max_cdeg[0] = a.servo1_max_cdeg;
    d->min_cdeg[1] = a.servo2_min_cdeg;
    d->max_cdeg[1] = a.servo2_max_cdeg;
    d->level_cdeg[0] = a.level1_cdeg;
    d->level_cdeg[1] = a.level2_cdeg;
#if BP_SERVO_COUNT == 3
    d->min_cdeg[2] = a.servo3_min_cdeg;
    d->max_cdeg[2] = a.servo3_max_cdeg;
    d->level_cdeg[2] = a.level3_cdeg;
#endif
    /* hold where the servos are (inside the new limits) until the first set-point */
    for (ch = 0; ch < BP_SERVO_COUNT; ++ch)
        d->target_cdeg[ch] = clamp16(out_cdeg(d->out_mcdeg[ch]), d->min_cdeg[ch], d->max_cdeg[ch]);
    d->state = BP_STATE_ARMED;
    d->fault_bits = (uint16_t)(d->fault_bits & ~(BP_FAULT_WATCHDOG | BP_FAULT_CLAMPED));
    d->last_feed_us = now_us;
    send_ack(d, f->type, f->seq);
}

static void handle_setpoint(bp_device_t *d, const bp_frame_t *f, uint32_t now_us)
{
    bp_setpoint_t s;
    int16_t want[BP_SERVO_COUNT];
    unsigned ch;
    uint8_t clamped = 0;
    check_watchdog(d, now_us);
    if (d->state != BP_STATE_ARMED) {
        d->rejected_setpoints = (uint16_t)(d->rejected_setpoints + 1u);
        return;
    }
    bp_unpack_setpoint(f->payload, &s);
    want[0] = s.servo1_cdeg;
    want[1] = s.servo2_cdeg;
#if BP_SERVO_COUNT == 3
    want[2] = s.servo3_cdeg;
#endif
    for (ch = 0; ch < BP_SERVO_COUNT; ++ch) {
        int16_t t = clamp16(want[ch], d->min_cdeg[ch], d->max_cdeg[ch]);
        clamped = (uint8_t)(clamped | (t != want[ch]));
        d->target_cdeg[ch] = t;
    }
    if (clamped)
        d->fault_bits = (uint16_t)(d->fault_bits | BP_FAULT_CLAMPED);
    else
        d->fault_bits = (uint16_t)(d->fault_bits & ~BP_FAULT_CLAMPED);
    d->last_feed_us = now_us;
    d->last_setpoint_seq = f->seq;
    d->echo_host_time_us = s.host_time_us;
    if (d->telemetry_on_setpoint)
        send_telemetry(d, now_us);
}

static int config_get(const bp_device_t *d, uint8_t key, int32_t *value)
{
    switch (key) {
    case BP_CFG_TELEMETRY_PERIOD_MS: *value = d->telemetry_period_ms; return 1;
    case BP_CFG_TELEMETRY_ON_SETPOINT: *value = d->telemetry_on_setpoint; return 1;
    case BP_CFG_LEVEL_SLEW_DEG_PER_S: *value = d->level_slew_deg_per_s; return 1;
#ifdef BP_TOUCH
    case BP_CFG_TOUCH_RATE_HZ: *value = d->touch.rate_hz; return 1;
#endif
    default: return 0;
    }
}

static void handle_set_config(bp_device_t *d, const bp_frame_t *f)
{
    bp_set_config_t c;
    int32_t old;
    bp_unpack_set_config(f->payload, &c);
    if (!config_get(d, c.key, &old)) {
        send_nak(d, f->type, f->seq, BP_ERR_UNKNOWN_KEY);
        return;
    }
    if (d->state == BP_STATE_ARMED && c.key != BP_CFG_TOUCH_RATE_HZ) {
        send_nak(d, f->type, f->seq, BP_ERR_BAD_STATE);
        return;
    }
    switch (c.key) {
#ifdef BP_TOUCH
    case BP_CFG_TOUCH_RATE_HZ:
        if (c.value < 0 || c.value > (int32_t)BP_TOUCH_MAX_RATE_HZ) {
            send_nak(d, f->type, f->seq, BP_ERR_BAD_ARGUMENT);
            return;
        }
        bp_touch_set_rate(&d->touch, (uint16_t)c.value, d->last_tick_us);
        break;
#endif
    case BP_CFG_TELEMETRY_PERIOD_MS:
        if (c.value < 5 || c.value > 1000) {
            send_nak(d, f->type, f->seq, BP_ERR_BAD_ARGUMENT);
            return;
        }
        d->telemetry_period_ms = (uint16_t)c.value;
        break;
    case BP_CFG_TELEMETRY_ON_SETPOINT:
        if (c.value < 0 || c.value > 1) {
            send_nak(d, f->type, f->seq, BP_ERR_BAD_ARGUMENT);
            return;
        }
        d->telemetry_on_setpoint = (uint8_t)c.value;
        break;
    default: /* BP_CFG_LEVEL_SLEW_DEG_PER_S */
        if (c.value < 1 || c.value > 65535) {
            send_nak(d, f->type, f->seq, BP_ERR_BAD_ARGUMENT);
            return;
        }
        d->level_slew_deg_per_s = (uint16_t)c.value;
        break;
    }
    send_config_value(d, c.key, c.value);
}

static void handle_frame(bp_device_t *d, const bp_frame_t *f, uint32_t now_us)
{
    d->rx_frames_ok = (uint16_t)(d->rx_frames_ok + 1u);
    switch (f->type) {
    case BP_MSG_HELLO: {
        bp_hello_t h;
        bp_unpack_hello(f->payload, &h);
        d->hello_ok = (uint8_t)(h.proto_major == BP_PROTOCOL_MAJOR);
        d->version_mismatch = (uint8_t)!d->hello_ok;
        if (d->version_mismatch)
            d->fault_bits = (uint16_t)(d->fault_bits | BP_FAULT_VERSION_MISMATCH);
        else
            d->fault_bits = (uint16_t)(d->fault_bits & ~BP_FAULT_VERSION_MISMATCH);
        send_hello_reply(d, h.nonce, (uint8_t)(h.proto_major < 2));
        break;
    }
    case BP_MSG_ARM:
        handle_arm(d, f, now_us);
        break;
    case BP_MSG_SETPOINT:
        handle_setpoint(d, f, now_us);
        break;
    case BP_MSG_DISARM:
        if (d->state == BP_STATE_ARMED || d->state == BP_STATE_FAILSAFE) {
            d->state = BP_STATE_IDLE;
            set_target_level(d);
        }
        send_ack(d, f->type, f->seq);
        break;
    case BP_MSG_PING: {
        bp_ping_t p;
        bp_pong_t r;
        uint8_t buf[BP_LEN_PONG];
        bp_unpack_ping(f->payload, &p);
        r.echo_host_time_us = p.host_time_us;
        r.device_time_us = now_us;
        send(d, BP_MSG_PONG, buf, bp_pack_pong(&r, buf));
        break;
    }
    case BP_MSG_GET_CONFIG: {
        int32_t value;
        if (config_get(d, f->payload[0], &value))
            send_config_value(d, f->payload[0], value);
        else
            send_nak(d, f->type, f->seq, BP_ERR_UNKNOWN_KEY);
        break;
    }
    case BP_MSG_SET_CONFIG:
        handle_set_config(d, f);
        break;
    default: /* a device -> host type sent to the device */
        send_nak(d, f->type, f->seq, BP_ERR_UNKNOWN_TYPE);
        break;
    }
}

static void rx_bad(bp_device_t *d)
{
    d->rx_bad_frames = (uint16_t)(d->rx_bad_frames + 1u);
    d->fault_bits = (uint16_t)(d->fault_bits | BP_FAULT_RX_ERROR);
}

void bp_device_rx_byte(bp_device_t *d, uint8_t byte, uint32_t now_us)
{
    bp_frame_t f;
    bp_decode_result_t r;
    if (byte != 0) {
        if (d->rx_discarding)
            return;
        if (d->rx_len >= BP_MAX_ENCODED_LEN) {
            rx_bad(d);
            d->rx_discarding = 1;
            d->rx_len = 0;
            return;
        }
        d->rx_buf[d->rx_len++] = byte;
        return;
    }
    if (d->rx_discarding) {
        d->rx_discarding = 0;
        return;
    }
    if (d->rx_len == 0)
        return;
    r = bp_decode_frame(d->rx_buf, d->rx_len, &f);
    d->rx_len = 0;
    if (d->state == BP_STATE_BOOT) /* nothing is handled before boot has finished */
        return;
    switch (r) {
    case BP_DECODE_OK:
        handle_frame(d, &f, now_us);
        break;
    case BP_DECODE_UNKNOWN_TYPE:
        d->rx_frames_ok = (uint16_t)(d->rx_frames_ok + 1u);
        send_nak(d, f.type, f.seq, BP_ERR_UNKNOWN_TYPE);
        break;
    case BP_DECODE_LENGTH:
        d->rx_frames_ok = (uint16_t)(d->rx_frames_ok + 1u);
        send_nak(d, f.type, f.seq, BP_ERR_BAD_LENGTH);
        break;
    default:
        rx_bad(d);
        break;
    }
}

#ifdef BP_TOUCH
/* the panel: start a reading when one is due, send the one the port finished (bp_touch.h) */
static void touch_tick(bp_device_t *d, uint32_t now_us)
{
    bp_touch_raw_t raw;
    if (bp_touch_due(&d->touch, now_us))
        bp_hal_touch_start(now_us);
    if (bp_hal_touch_poll(&raw)) {
        bp_touch_sample_t m;
        uint8_t p[BP_LEN_TOUCH_SAMPLE];
        bp_touch_process(&d->touch, &raw, &m);
        send(d, BP_MSG_TOUCH_SAMPLE, p, bp_pack_touch_sample(&m, p));
    }
}
#endif

void bp_device_tick(bp_device_t *d, uint32_t now_us)
{
    uint32_t dt, step;
    unsigned ch;
    uint8_t limited = 0;
    if (d->state == BP_STATE_BOOT) {
        for (ch = 0; ch < BP_SERVO_COUNT; ++ch)
            bp_hal_servo_write((uint8_t)ch, out_cdeg(d->out_mcdeg[ch]));
        d->state = BP_STATE_IDLE;
        d->last_tick_us = now_us;
        d->last_telemetry_us = now_us;
        send_hello_reply(d, 0, 0);
        return;
    }
    dt = (uint32_t)(now_us - d->last_tick_us);
    d->last_tick_us = now_us;
    if (dt > BP_MAX_TICK_US)
        dt = BP_MAX_TICK_US;
    check_watchdog(d, now_us);
    /* deg/s * us / 10 = 0.001 cdeg; fits 32 bits because dt <= 50 ms */
    step = (uint32_t)(d->state == BP_STATE_ARMED ? d->slew_deg_per_s : d->level_slew_deg_per_s) *
           dt / 10u;
    for (ch = 0; ch < BP_SERVO_COUNT; ++ch) {
        int32_t goal = (int32_t)d->target_cdeg[ch] * 1000;
        int32_t diff = goal - d->out_mcdeg[ch];
        if (diff > (int32_t)step) {
            d->out_mcdeg[ch] += (int32_t)step;
            limited = 1;
        } else if (diff < -(int32_t)step) {
            d->out_mcdeg[ch] -= (int32_t)step;
            limited = 1;
        } else {
            d->out_mcdeg[ch] = goal;
        }
        bp_hal_servo_write((uint8_t)ch, out_cdeg(d->out_mcdeg[ch]));
    }
    d->fault_bits = (uint16_t)(d->fault_bits & ~(BP_FAULT_SLEW_LIMITED | BP_FAULT_LEVELLING));
    if (limited)
        d->fault_bits = (uint16_t)(d->fault_bits | (d->state == BP_STATE_ARMED
                                                        ? BP_FAULT_SLEW_LIMITED
                                                        : BP_FAULT_LEVELLING));
    if ((uint32_t)(now_us - d->last_telemetry_us) >= (uint32_t)d->telemetry_period_ms * 1000u)
        send_telemetry(d, now_us);
#ifdef BP_TOUCH
    touch_tick(d, now_us);
#endif
}
