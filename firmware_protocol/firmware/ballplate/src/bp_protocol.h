/* ballplate serial protocol v2: CRC, COBS, frames and message packing (spec: PROTOCOL.md).
 * Portable C99, no dynamic allocation, no I/O. The build's servo count (BP_SERVO_COUNT, 2 or 3:
 * the rig's, from the generated bp_servo_config.h or -DBP_SERVO_COUNT) sets the lengths of ARM,
 * SETPOINT and TELEMETRY: the third servo's fields are appended to the two-servo layout. */
#ifndef BP_PROTOCOL_H
#define BP_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#ifdef BP_HAVE_SERVO_CONFIG
#include "bp_servo_config.h"
#endif
#ifndef BP_SERVO_COUNT
#define BP_SERVO_COUNT 2
#endif
#if BP_SERVO_COUNT != 2 && BP_SERVO_COUNT != 3
#error "BP_SERVO_COUNT must be 2 or 3"
#endif

#define BP_PROTOCOL_MAJOR 2
#define BP_PROTOCOL_MINOR 1
#define BP_MAX_PAYLOAD_LEN 48
#define BP_MAX_FRAME_LEN (2 + BP_MAX_PAYLOAD_LEN + 2)
#define BP_MAX_ENCODED_LEN (BP_MAX_FRAME_LEN + 1)
#define BP_MIN_FRAME_LEN 4
/* the line speed of the firmware and the default of every host tool (codec.DEFAULT_BAUDRATE):
 * 0 % clock error on a 16 MHz AVR, where 115200 baud is off by -3.5 %/+2.1 % */
#define BP_DEFAULT_BAUD 250000UL

/* message types: host -> device 0x01..0x7F, device -> host 0x81..0xFF */
enum {
    BP_MSG_HELLO = 0x01,
    BP_MSG_ARM = 0x02,
    BP_MSG_SETPOINT = 0x03,
    BP_MSG_DISARM = 0x04,
    BP_MSG_PING = 0x05,
    BP_MSG_GET_CONFIG = 0x06,
    BP_MSG_SET_CONFIG = 0x07,
    BP_MSG_HELLO_REPLY = 0x81,
    BP_MSG_TELEMETRY = 0x82,
    BP_MSG_ACK = 0x83,
    BP_MSG_NAK = 0x84,
    BP_MSG_PONG = 0x85,
    BP_MSG_CONFIG_VALUE = 0x86,
    BP_MSG_TOUCH_SAMPLE = 0x87 /* 2.1: bp_touch.h */
};

/* payload lengths */
enum {
    BP_LEN_HELLO = 6,
    BP_LEN_ARM = 20 + 6 * (BP_SERVO_COUNT - 2),
    BP_LEN_SETPOINT = 8 + 2 * (BP_SERVO_COUNT - 2),
    BP_LEN_DISARM = 0,
    BP_LEN_PING = 4,
    BP_LEN_GET_CONFIG = 1,
    BP_LEN_SET_CONFIG = 5,
    BP_LEN_HELLO_REPLY = 17,
    BP_LEN_HELLO_REPLY_V1 = 16, /* the version-1 layout: the answer to a major-1 HELLO */
    BP_LEN_TELEMETRY = 28 + 2 * (BP_SERVO_COUNT - 2),
    BP_LEN_ACK = 2,
    BP_LEN_NAK = 4,
    BP_LEN_PONG = 8,
    BP_LEN_CONFIG_VALUE = 5,
    BP_LEN_TOUCH_SAMPLE = 19
};

enum { BP_STATE_BOOT = 0, BP_STATE_IDLE = 1, BP_STATE_ARMED = 2, BP_STATE_FAILSAFE = 3 };

enum {
    BP_FAULT_WATCHDOG = 1u << 0,
    BP_FAULT_CLAMPED = 1u << 1,
    BP_FAULT_SLEW_LIMITED = 1u << 2,
    BP_FAULT_RX_ERROR = 1u << 3,
    BP_FAULT_LEVELLING = 1u << 4,
    BP_FAULT_VERSION_MISMATCH = 1u << 5
};

enum {
    BP_ERR_UNKNOWN_TYPE = 1,
    BP_ERR_BAD_LENGTH = 2,
    BP_ERR_VERSION_MISMATCH = 3,
    BP_ERR_NO_HELLO = 4,
    BP_ERR_STALE_BOOT_ID = 5,
    BP_ERR_BAD_ARGUMENT = 6,
    BP_ERR_UNKNOWN_KEY = 7,
    BP_ERR_BAD_STATE = 8
};

enum {
    BP_CFG_TELEMETRY_PERIOD_MS = 1,
    BP_CFG_TELEMETRY_ON_SETPOINT = 2,
    BP_CFG_LEVEL_SLEW_DEG_PER_S = 3,
    BP_CFG_TOUCH_RATE_HZ = 4 /* 2.1, BP_CAP_TOUCH_PANEL devices only */
};

enum {
    BP_CAP_SERVO_FEEDBACK = 1u << 0,
    BP_CAP_SIMULATED = 1u << 1,
    BP_CAP_TELEMETRY_ON_SETPOINT = 1u << 2,
    BP_CAP_TOUCH_PANEL = 1u << 3 /* 2.1: a 4-wire touch panel is wired (bp_touch.h) */
};

/* why a frame was dropped (same names and order as codec.DROP_REASONS) */
typedef enum {
    BP_DECODE_OK = 0,
    BP_DECODE_COBS,
    BP_DECODE_SHORT,
    BP_DECODE_CRC,
    BP_DECODE_UNKNOWN_TYPE,
    BP_DECODE_LENGTH,
    BP_DECODE_OVERSIZE
} bp_decode_result_t;

typedef struct { uint8_t proto_major, proto_minor; uint32_t nonce; } bp_hello_t;
typedef struct {
    uint16_t watchdog_ms, slew_limit_deg_per_s;
    int16_t servo1_min_cdeg, servo1_max_cdeg, servo2_min_cdeg, servo2_max_cdeg;
    int16_t level1_cdeg, level2_cdeg;
    uint32_t boot_id;
    int16_t servo3_min_cdeg, servo3_max_cdeg, level3_cdeg; /* BP_SERVO_COUNT 3 only */
} bp_arm_t;
typedef struct {
    int16_t servo1_cdeg, servo2_cdeg;
    uint32_t host_time_us;
    int16_t servo3_cdeg; /* BP_SERVO_COUNT 3 only */
} bp_setpoint_t;
typedef struct { uint32_t host_time_us; } bp_ping_t;
typedef struct { uint8_t key; } bp_get_config_t;
typedef struct { uint8_t key; int32_t value; } bp_set_config_t;
typedef struct {
    uint8_t proto_major, proto_minor, fw_major, fw_minor, fw_patch, max_frame_len;
    uint16_t capabilities;
    uint32_t boot_id, nonce;
    uint8_t servo_count;
} bp_hello_reply_t;
typedef struct {
    uint8_t state, last_seq;
    uint16_t fault_bits;
    uint32_t boot_id, echo_host_time_us, device_time_us;
    int16_t servo1_cdeg, servo2_cdeg;
    uint16_t rx_bad_frames, rejected_setpoints, watchdog_trips, rx_frames_ok;
    int16_t servo3_cdeg; /* BP_SERVO_COUNT 3 only */
} bp_telemetry_t;
typedef struct { uint8_t acked_type, acked_seq; } bp_ack_t;
typedef struct { uint8_t acked_type, acked_seq, error, state; } bp_nak_t;
typedef struct { uint32_t echo_host_time_us, device_time_us; } bp_pong_t;
typedef struct { uint8_t key; int32_t value; } bp_config_value_t;

/* CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF); check value of "123456789" is 0x29B1 */
uint16_t bp_crc16(const uint8_t *data, size_t len);

/* COBS encode len bytes into out (capacity cap, no delimiter written); returns the encoded
 * length or 0 if out is too small. */
size_t bp_cobs_encode(const uint8_t *in, size_t len, uint8_t *out, size_t cap);
/* COBS decode; returns the decoded length, or (size_t)-1 on malformed input or overflow. */
size_t bp_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t cap);

/* payload length of a message type, or -1 if the type is unknown */
int bp_payload_len(uint8_t type);

/* frame: type, seq, payload, CRC little-endian; COBS-encoded, delimiter appended.
 * out needs BP_MAX_ENCODED_LEN + 1 bytes. Returns bytes written (0 if payload too long). */
size_t bp_encode_frame(uint8_t type, uint8_t seq, const uint8_t *payload, size_t payload_len,
                       uint8_t *out);

typedef struct {
    uint8_t type, seq;
    uint8_t payload_len;
    uint8_t payload[BP_MAX_PAYLOAD_LEN];
} bp_frame_t;

/* Decode the bytes between two delimiters. On BP_DECODE_UNKNOWN_TYPE and BP_DECODE_LENGTH the
 * CRC was good and frame->type / frame->seq are valid (the device NAKs those). */
bp_decode_result_t bp_decode_frame(const uint8_t *enc, size_t len, bp_frame_t *frame);

/* message <-> payload (little-endian); pack returns the payload length */
size_t bp_pack_hello(const bp_hello_t *m, uint8_t *p);
size_t bp_pack_arm(const bp_arm_t *m, uint8_t *p);
size_t bp_pack_setpoint(const bp_setpoint_t *m, uint8_t *p);
size_t bp_pack_ping(const bp_ping_t *m, uint8_t *p);
size_t bp_pack_get_config(const bp_get_config_t *m, uint8_t *p);
size_t bp_pack_set_config(const bp_set_config_t *m, uint8_t *p);
size_t bp_pack_hello_reply(const bp_hello_reply_t *m, uint8_t *p);
size_t bp_pack_telemetry(const bp_telemetry_t *m, uint8_t *p);
size_t bp_pack_ack(const bp_ack_t *m, uint8_t *p);
size_t bp_pack_nak(const bp_nak_t *m, uint8_t *p);
size_t bp_pack_pong(const bp_pong_t *m, uint8_t *p);
size_t bp_pack_config_value(const bp_config_value_t *m, uint8_t *p);
void bp_unpack_hello(const uint8_t *p, bp_hello_t *m);
void bp_unpack_arm(const uint8_t *p, bp_arm_t *m);
void bp_unpack_setpoint(const uint8_t *p, bp_setpoint_t *m);
void bp_unpack_ping(const uint8_t *p, bp_ping_t *m);
void bp_unpack_get_config(const uint8_t *p, bp_get_config_t *m);
void bp_unpack_set_config(const uint8_t *p, bp_set_config_t *m);
void bp_unpack_hello_reply(const uint8_t *p, bp_hello_reply_t *m);
void bp_unpack_telemetry(const uint8_t *p, bp_telemetry_t *m);
void bp_unpack_ack(const uint8_t *p, bp_ack_t *m);
void bp_unpack_nak(const uint8_t *p, bp_nak_t *m);
void bp_unpack_pong(const uint8_t *p, bp_pong_t *m);
void bp_unpack_config_value(const uint8_t *p, bp_config_value_t *m);

#ifdef __cplusplus
}
#endif

#endif
