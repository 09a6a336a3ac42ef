/*
 * pqlf_controller_serial.c - pqlf_step_serial: the controller tick over the binary serial frames.
 *
 * The deframer is BinaryDeframer (controller/codecs/serial_codec.py) step for step, so the same
 * bytes give the same frames and the same rejections: it works on the bytes held from the last
 * tick followed by this tick's input, without copying them, and keeps what is left (always the
 * start of one frame, shorter than PQLF_SERIAL_MAX_FRAME) for the next tick.
 */
#include <string.h>

#define PQLF_CONTROLLER_IMPLEMENTATION
#include "pqlf_controller.h"
#include "pqlf_controller_internal.h"

#define HEADER_LEN 5u
#define CRC_LEN 2u

/* The bytes not consumed yet: state->held[0..n_held-1], then in[0..n_in-1], from pos on. */
typedef struct {
    const uint8_t *held;
    const uint8_t *in;
    uint32_t n_held;
    uint32_t n_in;
    uint32_t pos;
} stream;

static uint32_t remaining(const stream *b) { return b->n_held + b->n_in - b->pos; }

static uint8_t at(const stream *b, uint32_t i)
{
    uint32_t j = b->pos + i;
    return j < b->n_held ? b->held[j] : b->in[j - b->n_held];
}

/* bytearray.find(SYNC, from, to): the first j >= from with the sync in [j, j+1] < to, else -1. */
static int64_t find_sync(const stream *b, uint32_t from, uint32_t to)
{
    uint32_t n = remaining(b), j;
    if (to > n) {
        to = n;
    }
    for (j = from; j + 1 < to; ++j) {
        if (at(b, j) == PQLF_SERIAL_SYNC0 && at(b, j + 1) == PQLF_SERIAL_SYNC1) {
            return j;
        }
    }
    return -1;
}

/* CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF), a table byte at a time. */
static uint16_t crc16_update(uint16_t crc, uint8_t byte)
{
    return (uint16_t)(((uint32_t)crc << 8) ^ pqlf_crc16_table[((crc >> 8) ^ byte) & 0xFFu]);
}

/* Whether the frame of `total` bytes at `start` has a good CRC over LEN, TYPE, SEQ and the payload. */
static int crc_ok(const stream *b, uint32_t start, uint32_t total)
{
    uint16_t crc = 0xFFFFu, want = (uint16_t)(at(b, start + total - 2) | (at(b, start + total - 1) << 8));
    uint32_t i;
    for (i = start + 2; i < start + total - CRC_LEN; ++i) {
        crc = crc16_update(crc, at(b, i));
    }
    return crc == want;
}

static int32_t le16s(const stream *b, uint32_t i) { return (int16_t)(uint16_t)(at(b, i) | (at(b, i + 1) << 8)); }

static int32_t le32s(const stream *b, uint32_t i)
{
    uint32_t v = (uint32_t)at(b, i) | ((uint32_t)at(b, i + 1) << 8) | ((uint32_t)at(b, i + 2) << 16) |
                 ((uint32_t)at(b, i + 3) << 24);
    return (int32_t)v;
}

/* decode_sensor_frame + the SEQ check of SerialLink._decode: -1 when taken, else the rejection. */
static int take_serial_frame(pqlf_state *s, const stream *b, uint32_t length, int64_t tick)
{
    uint8_t type = at(b, 3), flags;
    int32_t heading, reason;
    if (type == PQLF_SERIAL_COMMAND || type == PQLF_SERIAL_STATUS) {
        return PQLF_REJECT_UNEXPECTED_TYPE;
    }
    if (type != PQLF_SERIAL_SONAR && type != PQLF_SERIAL_POSE) {
        return PQLF_REJECT_UNKNOWN_TYPE;
    }
    if (length != (type == PQLF_SERIAL_SONAR ? PQLF_SERIAL_SONAR_LEN : PQLF_SERIAL_POSE_LEN)) {
        return PQLF_REJECT_LENGTH;
    }
    flags = at(b, HEADER_LEN);
    heading = type == PQLF_SERIAL_POSE ? le16s(b, HEADER_LEN + 9) : 0; /* <Biih: flags, north, east, heading */
    if (type == PQLF_SERIAL_POSE && ((flags & ~(PQLF_SERIAL_POSE_POSITION | PQLF_SERIAL_POSE_HEADING)) || !flags)) {
        return PQLF_REJECT_FIELD;
    }
    if (heading < -PQLF_SERIAL_HEADING_LIMIT || heading > PQLF_SERIAL_HEADING_LIMIT) {
        return PQLF_REJECT_RANGE;
    }
    reason = pqlf_i_counter_check(&s->seq[type == PQLF_SERIAL_POSE], at(b, 4), s->rx_ticks);
    if (reason >= 0) {
        return reason - PQLF_REJECT_ALIVE_REPEAT + PQLF_REJECT_SEQ_REPEAT;
    }
    if (type == PQLF_SERIAL_SONAR) {
        uint16_t ranges[3];
        ranges[0] = (uint16_t)le16s(b, HEADER_LEN);
        ranges[1] = (uint16_t)le16s(b, HEADER_LEN + 2);
        ranges[2] = (uint16_t)le16s(b, HEADER_LEN + 4);
        pqlf_i_take_ranges(s, ranges, tick);
        return -1;
    }
    if (flags & PQLF_SERIAL_POSE_POSITION) {
        pqlf_i_take_position(s, le32s(b, HEADER_LEN + 1), le32s(b, HEADER_LEN + 5), tick);
    }
    if (flags & PQLF_SERIAL_POSE_HEADING) {
        pqlf_i_take_heading(s, heading, tick);
    }
    return -1;
}

static void count(pqlf_state *s, int reason)
{
    if (reason >= 0) {
        pqlf_i_reject(s, reason);
    }
}

/* BinaryDeframer._resync_on_complete_frame: 1 when a complete good frame after a cut header wins. */
static int resync_on_complete(pqlf_state *s, stream *b)
{
    uint32_t n = remaining(b);
    int64_t r = find_sync(b, 2, n);
    while (r > 0) {
        uint32_t at_r = (uint32_t)r;
        if (n - at_r >= HEADER_LEN + CRC_LEN && at(b, at_r + 2) <= PQLF_SERIAL_MAX_PAYLOAD) {
            uint32_t total = HEADER_LEN + at(b, at_r + 2) + CRC_LEN;
            if (at_r + total <= n && crc_ok(b, at_r, total)) {
                count(s, PQLF_REJECT_TRUNCATED);
                b->pos += at_r;
                return 1;
            }
        }
        r = find_sync(b, at_r + 1, n);
    }
    return 0;
}

/* BinaryDeframer._step: consume one item; 0 when more bytes are needed. */
static int deframe_step(pqlf_state *s, stream *b, int64_t tick)
{
    int64_t start = find_sync(b, 0, remaining(b)), resync;
    uint32_t n, length, total;
    if (start < 0) {
        uint32_t keep = remaining(b) > 0 && at(b, remaining(b) - 1) == PQLF_SERIAL_SYNC0;
        if (remaining(b) > keep) {
            count(s, PQLF_REJECT_GARBAGE);
            b->pos += remaining(b) - keep;
        }
        return 0;
    }
    if (start > 0) {
        count(s, PQLF_REJECT_GARBAGE);
        b->pos += (uint32_t)start;
    }
    n = remaining(b);
    if (n < 3) {
        return 0;
    }
    length = at(b, 2);
    if (length > PQLF_SERIAL_MAX_PAYLOAD) {
        if (length == PQLF_SERIAL_SYNC0 && n < 4) {
            return 0; /* maybe a new sync: wait for its second byte */
        }
        count(s, length == PQLF_SERIAL_SYNC0 && at(b, 3) == PQLF_SERIAL_SYNC1 ? PQLF_REJECT_TRUNCATED : PQLF_REJECT_LENGTH);
        b->pos += 2;
        return 1;
    }
    total = HEADER_LEN + length + CRC_LEN;
    if (n < total) {
        return resync_on_complete(s, b);
    }
    if (crc_ok(b, 0, total)) {
        count(s, take_serial_frame(s, b, length, tick));
        b->pos += total;
        return 1;
    }
    resync = find_sync(b, 2, total + 1); /* a sync starting inside this frame */
    if (resync > 0) {
        count(s, PQLF_REJECT_TRUNCATED);
        b->pos += (uint32_t)resync;
        return 1;
    }
    count(s, PQLF_REJECT_CHECKSUM);
    b->pos += at(b, total - 1) == PQLF_SERIAL_SYNC0 && n == total ? total - 1 : total;
    return 1;
}

/* BinaryDeframer.feed: every item of held + input, then keep the rest; an empty feed flushes. */
static void feed(pqlf_state *s, const uint8_t *bytes_in, uint32_t n, int64_t tick)
{
    stream b;
    uint8_t rest[PQLF_SERIAL_MAX_FRAME];
    uint32_t keep, i;
    if (n == 0) {
        if (s->n_held) {
            count(s, PQLF_REJECT_TRUNCATED);
            s->n_held = 0;
        }
        return;
    }
    b.held = s->held;
    b.n_held = s->n_held;
    b.in = bytes_in;
    b.n_in = n;
    b.pos = 0;
    while (deframe_step(s, &b, tick)) {
    }
    keep = remaining(&b); /* the start of one frame: always below PQLF_SERIAL_MAX_FRAME */
    keep = keep > PQLF_SERIAL_MAX_FRAME ? PQLF_SERIAL_MAX_FRAME : keep;
    for (i = 0; i < keep; ++i) {
        rest[i] = at(&b, remaining(&b) - keep + i);
    }
    memcpy(s->held, rest, keep);
    s->n_held = (uint8_t)keep;
}

/* --- the frames out (encode_command_frame, encode_status_frame) ---------------------------------- */

static void put16(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)((v >> 8) & 0xFFu);
}

static uint32_t put_frame(uint8_t *out, uint8_t type, const uint8_t *payload, int64_t tick)
{
    uint16_t crc = 0xFFFFu;
    uint32_t i, len = PQLF_SERIAL_COMMAND_LEN; /* = PQLF_SERIAL_STATUS_LEN (the generator checks) */
    out[0] = PQLF_SERIAL_SYNC0;
    out[1] = PQLF_SERIAL_SYNC1;
    out[2] = (uint8_t)len;
    out[3] = type;
    out[4] = (uint8_t)(tick & 0xFF);
    memcpy(out + HEADER_LEN, payload, len);
    for (i = 2; i < HEADER_LEN + len; ++i) {
        crc = crc16_update(crc, out[i]);
    }
    put16(out + HEADER_LEN + len, crc);
    return HEADER_LEN + len + CRC_LEN;
}

static void put_tick(uint8_t *p, int64_t tick)
{
    uint32_t t = (uint32_t)tick;
    put16(p, t & 0xFFFFu);
    put16(p + 2, t >> 16);
}

uint32_t pqlf_step_serial(pqlf_state *s, const uint8_t *bytes_in, uint32_t n, int64_t now_tick, uint8_t *out,
                          uint32_t cap, pqlf_decision *decision)
{
    pqlf_decision local;
    pqlf_decision *d = decision ? decision : &local;
    uint8_t payload[PQLF_SERIAL_COMMAND_LEN];
    uint32_t written = 0;
    pqlf_i_begin(s, d);
    feed(s, bytes_in, n, now_tick);
    pqlf_i_decide(s, now_tick, d);
    if (cap < PQLF_SERIAL_OUT_BYTES / 2) {
        return 0;
    }
    payload[0] = d->mode;
    payload[1] = d->class_id;
    put16(payload + 2, (uint32_t)d->steering_cdeg);
    put16(payload + 4, (uint32_t)d->speed_mmps);
    put_tick(payload + 6, now_tick);
    written = put_frame(out, PQLF_SERIAL_COMMAND, payload, now_tick);
    if (pqlf_i_status_due(s, now_tick) && cap >= PQLF_SERIAL_OUT_BYTES) {
        payload[0] = d->mode;
        payload[1] = pqlf_i_status_faults(s, d);
        put16(payload + 2, pqlf_i_saturate16(s->rejected_total));
        put16(payload + 4, pqlf_i_saturate16(s->long_loops));
        written += put_frame(out + written, PQLF_SERIAL_STATUS, payload, now_tick);
    }
    return written;
}
