/* 4-wire resistive touch panel: arithmetic, schedule and message (see bp_touch.h). */
#include "bp_touch.h"

#include "bp_protocol.h"

void bp_touch_init(bp_touch_t *t)
{
    t->rate_hz = 0;
    t->next_us = 0;
    t->seq = 0;
    t->last_x = t->last_y = 0;
    t->was_touched = 0;
}

void bp_touch_set_rate(bp_touch_t *t, uint16_t rate_hz, uint32_t now_us)
{
    t->rate_hz = rate_hz;
    t->next_us = now_us;
}

uint8_t bp_touch_due(bp_touch_t *t, uint32_t now_us)
{
    uint32_t period_us;
    if (!t->rate_hz || (uint32_t)(now_us - t->next_us) >= 0x80000000u)
        return 0;
    period_us = (uint32_t)(1000000ul / t->rate_hz);
    t->next_us += period_us;
    if ((uint32_t)(now_us - t->next_us) < 0x80000000u)
        t->next_us = now_us + period_us; /* a period behind: skip ahead, no burst */
    return 1;
}

uint16_t bp_touch_pressure(uint16_t z1, uint16_t z2)
{
    int32_t p = (int32_t)BP_TOUCH_FULL_SCALE - ((int32_t)z2 - (int32_t)z1);
    if (p < 0)
        return 0;
    return p > (int32_t)BP_TOUCH_FULL_SCALE ? (uint16_t)BP_TOUCH_FULL_SCALE : (uint16_t)p;
}

void bp_touch_process(bp_touch_t *t, const bp_touch_raw_t *raw, bp_touch_sample_t *out)
{
    out->device_time_us = raw->t_x_us;
    out->sample_seq = t->seq++;
    out->raw_x = raw->x;
    out->raw_y = raw->y;
    out->pressure = bp_touch_pressure(raw->z1, raw->z2);
    out->xy_offset_us = raw->xy_offset_us;
    out->flags = 0;
    out->filtered_x = out->filtered_y = 0;
    if (out->pressure >= BP_TOUCH_PRESSURE_MIN) {
        out->flags |= BP_TOUCH_FLAG_TOUCH;
        if (t->was_touched) {
            out->filtered_x = (uint16_t)(((uint32_t)t->last_x + raw->x + 1u) >> 1);
            out->filtered_y = (uint16_t)(((uint32_t)t->last_y + raw->y + 1u) >> 1);
        } else {
            out->filtered_x = raw->x;
            out->filtered_y = raw->y;
            out->flags |= BP_TOUCH_FLAG_FILTER_RESET;
        }
        t->last_x = raw->x;
        t->last_y = raw->y;
        t->was_touched = 1;
    } else {
        t->was_touched = 0;
    }
}

static void put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }

size_t bp_pack_touch_sample(const bp_touch_sample_t *m, uint8_t *p)
{
    put_u16(p, (uint16_t)m->device_time_us);
    put_u16(p + 2, (uint16_t)(m->device_time_us >> 16));
    put_u16(p + 4, m->sample_seq);
    put_u16(p + 6, m->raw_x);
    put_u16(p + 8, m->raw_y);
    put_u16(p + 10, m->pressure);
    put_u16(p + 12, m->filtered_x);
    put_u16(p + 14, m->filtered_y);
    put_u16(p + 16, m->xy_offset_us);
    p[18] = m->flags;
    return BP_LEN_TOUCH_SAMPLE;
}

void bp_unpack_touch_sample(const uint8_t *p, bp_touch_sample_t *m)
{
    m->device_time_us = (uint32_t)get_u16(p) | ((uint32_t)get_u16(p + 2) << 16);
    m->sample_seq = get_u16(p + 4);
    m->raw_x = get_u16(p + 6);
    m->raw_y = get_u16(p + 8);
    m->pressure = get_u16(p + 10);
    m->filtered_x = get_u16(p + 12);
    m->filtered_y = get_u16(p + 14);
    m->xy_offset_us = get_u16(p + 16);
    m->flags = p[18];
}
