/* ballplate serial protocol v1: CRC, COBS, frames and message packing. */
#include "bp_protocol.h"

#include <string.h>

uint16_t bp_crc16(const uint8_t *data, size_t len)
{
    /* byte-wise CCITT update without a table (the shifts of the bit-serial loop folded
     * together): 16-bit operations only, about 30 cycles per byte on an AVR instead of ~200 */
    uint16_t crc = 0xFFFFu;
    size_t i;
    for (i = 0; i < len; ++i) {
        uint16_t x = (uint16_t)(((crc >> 8) ^ data[i]) & 0xFFu);
        x = (uint16_t)(x ^ (x >> 4));
        crc = (uint16_t)((uint16_t)(crc << 8) ^ (uint16_t)(x << 12) ^ (uint16_t)(x << 5) ^ x);
    }
    return crc;
}

size_t bp_cobs_encode(const uint8_t *in, size_t len, uint8_t *out, size_t cap)
{
    size_t code_pos = 0, o = 1, i;
    uint8_t code = 1;
    if (cap == 0)
        return 0;
    for (i = 0; i < len; ++i) {
        if (in[i] == 0) {
            out[code_pos] = code;
            code_pos = o++;
            code = 1;
        } else {
            if (o >= cap)
                return 0;
            out[o++] = in[i];
            if (++code == 0xFF) {
                out[code_pos] = code;
                code_pos = o++;
                code = 1;
            }
        }
        if (o > cap)
            return 0;
    }
    if (code_pos >= cap)
        return 0;
    out[code_pos] = code;
    return o;
}

size_t bp_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t cap)
{
    size_t i = 0, o = 0, j, k;
    while (i < len) {
        uint8_t code = in[i];
        if (code == 0 || i + code > len)
            return (size_t)-1;
        j = i + code;
        for (k = i + 1; k < j; ++k) {
            if (in[k] == 0 || o >= cap)
                return (size_t)-1;
            out[o++] = in[k];
        }
        if (code != 0xFF && j < len) {
            if (o >= cap)
                return (size_t)-1;
            out[o++] = 0;
        }
        i = j;
    }
    return o;
}

int bp_payload_len(uint8_t type)
{
    switch (type) {
    case BP_MSG_HELLO: return BP_LEN_HELLO;
    case BP_MSG_ARM: return BP_LEN_ARM;
    case BP_MSG_SETPOINT: return BP_LEN_SETPOINT;
    case BP_MSG_DISARM: return BP_LEN_DISARM;
    case BP_MSG_PING: return BP_LEN_PING;
    case BP_MSG_GET_CONFIG: return BP_LEN_GET_CONFIG;
    case BP_MSG_SET_CONFIG: return BP_LEN_SET_CONFIG;
    case BP_MSG_HELLO_REPLY: return BP_LEN_HELLO_REPLY;
    case BP_MSG_TELEMETRY: return BP_LEN_TELEMETRY;
    case BP_MSG_ACK: return BP_LEN_ACK;
    case BP_MSG_NAK: return BP_LEN_NAK;
    case BP_MSG_PONG: return BP_LEN_PONG;
    case BP_MSG_CONFIG_VALUE: return BP_LEN_CONFIG_VALUE;
    case BP_MSG_TOUCH_SAMPLE: return BP_LEN_TOUCH_SAMPLE;
    default: return -1;
    }
}

size_t bp_encode_frame(uint8_t type, uint8_t seq, const uint8_t *payload, size_t payload_len,
                       uint8_t *out)
{
    uint8_t raw[BP_MAX_FRAME_LEN];
    uint16_t crc;
    size_t n;
    if (payload_len > BP_MAX_PAYLOAD_LEN)
        return 0;
    raw[0] = type;
    raw[1] = seq;
    if (payload_len)
        memcpy(raw + 2, payload, payload_len);
    crc = bp_crc16(raw, payload_len + 2);
    raw[payload_len + 2] = (uint8_t)(crc & 0xFFu);
    raw[payload_len + 3] = (uint8_t)(crc >> 8);
    n = bp_cobs_encode(raw, payload_len + 4, out, BP_MAX_ENCODED_LEN);
    if (n == 0)
        return 0;
    out[n] = 0;
    return n + 1;
}

bp_decode_result_t bp_decode_frame(const uint8_t *enc, size_t len, bp_frame_t *frame)
{
    uint8_t raw[BP_MAX_FRAME_LEN];
    size_t n;
    int expect;
    if (len > BP_MAX_ENCODED_LEN)
        return BP_DECODE_OVERSIZE;
    n = bp_cobs_decode(enc, len, raw, sizeof raw);
    if (n == (size_t)-1)
        return BP_DECODE_COBS;
    if (n < BP_MIN_FRAME_LEN)
        return BP_DECODE_SHORT;
    if (bp_crc16(raw, n - 2) != (uint16_t)(raw[n - 2] | ((uint16_t)raw[n - 1] << 8)))
        return BP_DECODE_CRC;
    frame->type = raw[0];
    frame->seq = raw[1];
    expect = bp_payload_len(raw[0]);
    if (expect < 0)
        return BP_DECODE_UNKNOWN_TYPE;
    if ((size_t)expect != n - 4)
        return BP_DECODE_LENGTH;
    frame->payload_len = (uint8_t)expect;
    if (expect)
        memcpy(frame->payload, raw + 2, (size_t)expect);
    return BP_DECODE_OK;
}

/* little-endian helpers */
static void put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static void put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}
static uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }
static uint32_t get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
           ((uint32_t)p[3] << 24);
}
static void put_i16(uint8_t *p, int16_t v) { put_u16(p, (uint16_t)v); }
static int16_t get_i16(const uint8_t *p)
{
    uint16_t u = get_u16(p);
    return (int16_t)(u >= 0x8000u ? (int32_t)u - 0x10000 : (int32_t)u);
}
static void put_i32(uint8_t *p, int32_t v) { put_u32(p, (uint32_t)v); }
static int32_t get_i32(const uint8_t *p)
{
    uint32_t u = get_u32(p);
    return u >= 0x80000000u ? -(int32_t)(~u) - 1 : (int32_t)u;
}

size_t bp_pack_hello(const bp_hello_t *m, uint8_t *p)
{
    p[0] = m->proto_major;
    p[1] = m->proto_minor;
    put_u32(p + 2, m->nonce);
    return BP_LEN_HELLO;
}

void bp_unpack_hello(const uint8_t *p, bp_hello_t *m)
{
    m->proto_major = p[0];
    m->proto_minor = p[1];
    m->nonce = get_u32(p + 2);
}

size_t bp_pack_arm(const bp_arm_t *m, uint8_t *p)
{
    put_u16(p, m->watchdog_ms);
    put_u16(p + 2, m->slew_limit_deg_per_s);
    put_i16(p + 4, m->servo1_min_cdeg);
    put_i16(p + 6, m->servo1_max_cdeg);
    put_i16(p + 8, m->servo2_min_cdeg);
    put_i16(p + 10, m->servo2_max_cdeg);
    put_i16(p + 12, m->level1_cdeg);
    put_i16(p + 14, m->level2_cdeg);
    put_u32(p + 16, m->boot_id);
#if BP_SERVO_COUNT == 3
    put_i16(p + 20, m->servo3_min_cdeg);
    put_i16(p + 22, m->servo3_max_cdeg);
    put_i16(p + 24, m->level3_cdeg);
#endif
    return BP_LEN_ARM;
}

void bp_unpack_arm(const uint8_t *p, bp_arm_t *m)
{
    m->watchdog_ms = get_u16(p);
    m->slew_limit_deg_per_s = get_u16(p + 2);
    m->servo1_min_cdeg = get_i16(p + 4);
    m->servo1_max_cdeg = get_i16(p + 6);
    m->servo2_min_cdeg = get_i16(p + 8);
    m->servo2_max_cdeg = get_i16(p + 10);
    m->level1_cdeg = get_i16(p + 12);
    m->level2_cdeg = get_i16(p + 14);
    m->boot_id = get_u32(p + 16);
#if BP_SERVO_COUNT == 3
    m->servo3_min_cdeg = get_i16(p + 20);
    m->servo3_max_cdeg = get_i16(p + 22);
    m->level3_cdeg = get_i16(p + 24);
#else
    m->servo3_min_cdeg = m->servo3_max_cdeg = m->level3_cdeg = 0;
#endif
}

size_t bp_pack_setpoint(const bp_setpoint_t *m, uint8_t *p)
{
    put_i16(p, m->servo1_cdeg);
    put_i16(p + 2, m->servo2_cdeg);
    put_u32(p + 4, m->host_time_us);
#if BP_SERVO_COUNT == 3
    put_i16(p + 8, m->servo3_cdeg);
#endif
    return BP_LEN_SETPOINT;
}

void bp_unpack_setpoint(const uint8_t *p, bp_setpoint_t *m)
{
    m->servo1_cdeg = get_i16(p);
    m->servo2_cdeg = get_i16(p + 2);
    m->host_time_us = get_u32(p + 4);
#if BP_SERVO_COUNT == 3
    m->servo3_cdeg = get_i16(p + 8);
#else
    m->servo3_cdeg = 0;
#endif
}

size_t bp_pack_ping(const bp_ping_t *m, uint8_t *p)
{
    put_u32(p, m->host_time_us);
    return BP_LEN_PING;
}

void bp_unpack_ping(const uint8_t *p, bp_ping_t *m) { m->host_time_us = get_u32(p); }

size_t bp_pack_get_config(const bp_get_config_t *m, uint8_t *p)
{
    p[0] = m->key;
    return BP_LEN_GET_CONFIG;
}

void bp_unpack_get_config(const uint8_t *p, bp_get_config_t *m) { m->key = p[0]; }

size_t bp_pack_set_config(const bp_set_config_t *m, uint8_t *p)
{
    p[0] = m->key;
    put_i32(p + 1, m->value);
    return BP_LEN_SET_CONFIG;
}

void bp_unpack_set_config(const uint8_t *p, bp_set_config_t *m)
{
    m->key = p[0];
    m->value = get_i32(p + 1);
}

size_t bp_pack_hello_reply(const bp_hello_reply_t *m, uint8_t *p)
{
    p[0] = m->proto_major;
    p[1] = m->proto_minor;
    p[2] = m->fw_major;
    p[3] = m->fw_minor;
    p[4] = m->fw_patch;
    p[5] = m->max_frame_len;
    put_u16(p + 6, m->capabilities);
    put_u32(p + 8, m->boot_id);
    put_u32(p + 12, m->nonce);
    p[16] = m->servo_count;
    return BP_LEN_HELLO_REPLY;
}

void bp_unpack_hello_reply(const uint8_t *p, bp_hello_reply_t *m)
{
    m->proto_major = p[0];
    m->proto_minor = p[1];
    m->fw_major = p[2];
    m->fw_minor = p[3];
    m->fw_patch = p[4];
    m->max_frame_len = p[5];
    m->capabilities = get_u16(p + 6);
    m->boot_id = get_u32(p + 8);
    m->nonce = get_u32(p + 12);
    m->servo_count = p[16];
}

size_t bp_pack_telemetry(const bp_telemetry_t *m, uint8_t *p)
{
    p[0] = m->state;
    p[1] = m->last_seq;
    put_u16(p + 2, m->fault_bits);
    put_u32(p + 4, m->boot_id);
    put_u32(p + 8, m->echo_host_time_us);
    put_u32(p + 12, m->device_time_us);
    put_i16(p + 16, m->servo1_cdeg);
    put_i16(p + 18, m->servo2_cdeg);
    put_u16(p + 20, m->rx_bad_frames);
    put_u16(p + 22, m->rejected_setpoints);
    put_u16(p + 24, m->watchdog_trips);
    put_u16(p + 26, m->rx_frames_ok);
#if BP_SERVO_COUNT == 3
    put_i16(p + 28, m->servo3_cdeg);
#endif
    return BP_LEN_TELEMETRY;
}

void bp_unpack_telemetry(const uint8_t *p, bp_telemetry_t *m)
{
    m->state = p[0];
    m->last_seq = p[1];
    m->fault_bits = get_u16(p + 2);
    m->boot_id = get_u32(p + 4);
    m->echo_host_time_us = get_u32(p + 8);
    m->device_time_us = get_u32(p + 12);
    m->servo1_cdeg = get_i16(p + 16);
    m->servo2_cdeg = get_i16(p + 18);
    m->rx_bad_frames = get_u16(p + 20);
    m->rejected_setpoints = get_u16(p + 22);
    m->watchdog_trips = get_u16(p + 24);
    m->rx_frames_ok = get_u16(p + 26);
#if BP_SERVO_COUNT == 3
    m->servo3_cdeg = get_i16(p + 28);
#else
    m->servo3_cdeg = 0;
#endif
}

size_t bp_pack_ack(const bp_ack_t *m, uint8_t *p)
{
    p[0] = m->acked_type;
    p[1] = m->acked_seq;
    return BP_LEN_ACK;
}

void bp_unpack_ack(const uint8_t *p, bp_ack_t *m)
{
    m->acked_type = p[0];
    m->acked_seq = p[1];
}

size_t bp_pack_nak(const bp_nak_t *m, uint8_t *p)
{
    p[0] = m->acked_type;
    p[1] = m->acked_seq;
    p[2] = m->error;
    p[3] = m->state;
    return BP_LEN_NAK;
}

void bp_unpack_nak(const uint8_t *p, bp_nak_t *m)
{
    m->acked_type = p[0];
    m->acked_seq = p[1];
    m->error = p[2];
    m->state = p[3];
}

size_t bp_pack_pong(const bp_pong_t *m, uint8_t *p)
{
    put_u32(p, m->echo_host_time_us);
    put_u32(p + 4, m->device_time_us);
    return BP_LEN_PONG;
}

void bp_unpack_pong(const uint8_t *p, bp_pong_t *m)
{
    m->echo_host_time_us = get_u32(p);
    m->device_time_us = get_u32(p + 4);
}

size_t bp_pack_config_value(const bp_config_value_t *m, uint8_t *p)
{
    p[0] = m->key;
    put_i32(p + 1, m->value);
    return BP_LEN_CONFIG_VALUE;
}

void bp_unpack_config_value(const uint8_t *p, bp_config_value_t *m)
{
    m->key = p[0];
    m->value = get_i32(p + 1);
}
