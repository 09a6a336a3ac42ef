/* SPDX-License-Identifier: MIT */
/*
 * pqlf_controller_serial.c - pqlf_step_serial: the controller tick over the binary serial frames.
 *
 * The deframer is BinaryDeframer (controller/codecs/serial_codec.py) step for step, so the same
 * bytes give the same frames and the same rejections: it works on the bytes held from the last
 * tick followed by this tick's input, without copying them, and keeps what is left (always the
 * start of one frame, shorter than PQLF_SERIAL_MAX_FRAME) for the next tick.
 */
#include <stdbool.h>
#include <string.h>

#define PQLF_CONTROLLER_IMPLEMENTATION
#include "pqlf_controller.h"
#include "pqlf_controller_internal.h"

#ifndef PQLF_CONTROLLER_NO_SERIAL

/* A frame: SYNC0 SYNC1 LEN TYPE SEQ, LEN bytes of payload, CRC-16 (little endian) over LEN..payload. */
#define HEADER_LEN 5u
#define CRC_LEN 2u
#define AT_LEN 2u /* offsets in the header */
#define AT_TYPE 3u
#define AT_SEQ 4u
/* offsets in the payloads: SONAR <HHH left, front, right; POSE <Biih flags, north, east, heading;
 * COMMAND <BBhhI mode, class, steering, speed, tick; STATUS <BBHHI mode, faults, rejected, long loops, tick */
#define SONAR_LEFT 0u
#define SONAR_FRONT 2u
#define SONAR_RIGHT 4u
#define POSE_FLAGS 0u
#define POSE_NORTH 1u
#define POSE_EAST 5u
#define POSE_HEADING 9u
#define OUT_MODE 0u
#define OUT_CLASS_OR_FAULTS 1u
#define OUT_STEERING_OR_REJECTED 2u
#define OUT_SPEED_OR_LONG_LOOPS 4u
#define OUT_TICK 6u
#define SIGNED_HEADER 3u /* LEN TYPE SEQ: the header bytes a secured frame's MAC covers */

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
static bool crc_ok(const stream *b, uint32_t start, uint32_t total)
{
    uint16_t crc = 0xFFFFu;
    uint16_t want = (uint16_t)(at(b, start + total - 2) | (at(b, start + total - 1) << 8));
    uint32_t i;
    for (i = start + AT_LEN; i < start + total - CRC_LEN; ++i) {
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

/* The largest payload the link accepts: a secured link's frames are longer. */
static uint32_t max_payload(const pqlf_state *s)
{
    return s->keyed ? PQLF_SERIAL_SEC_MAX_PAYLOAD : PQLF_SERIAL_MAX_PAYLOAD;
}

/* Whether a secured frame's CMAC_8 (after the plain payload and the FV's upper bytes) verifies over
 * LEN, TYPE, SEQ, the plain payload and the FV's upper bytes. */
static bool mac_ok(const pqlf_state *s, const stream *b, uint32_t length)
{
    uint8_t message[SIGNED_HEADER + PQLF_SERIAL_SEC_MAX_PAYLOAD];
    uint32_t n = SIGNED_HEADER + length - PQLF_SECOC_SERIAL_MAC_BYTES;
    uint32_t i;
    for (i = 0; i < SIGNED_HEADER + length; ++i) {
        message[i] = at(b, AT_LEN + i);
    }
    return pqlf_cmac_verify(&s->mac, message, n, message + n, PQLF_SECOC_SERIAL_MAC_BYTES);
}

/* A secured frame's whole FV: SEQ, then the 3 bytes after the plain payload of `plain_length`. */
static uint32_t frame_fv(const stream *b, uint32_t plain_length)
{
    uint8_t high[PQLF_SECOC_FV_HIGH_BYTES];
    uint32_t i;
    for (i = 0; i < PQLF_SECOC_FV_HIGH_BYTES; ++i) {
        high[i] = at(b, HEADER_LEN + plain_length + i);
    }
    return pqlf_i_fv_of(at(b, AT_SEQ), high);
}

/* The serial stream's name of a counter's rejection: PQLF_REJECT_ALIVE_* -> PQLF_REJECT_SEQ_*. */
static pqlf_reject seq_reason(pqlf_reject alive)
{
    return (pqlf_reject)(alive - PQLF_REJECT_ALIVE_REPEAT + PQLF_REJECT_SEQ_REPEAT);
}

/* The type's plain payload length (COMMAND and STATUS: theirs; any other type: 0). */
static uint32_t plain_length_of(uint8_t type)
{
    switch (type) {
    case PQLF_SERIAL_SONAR:
        return PQLF_SERIAL_SONAR_LEN;
    case PQLF_SERIAL_POSE:
        return PQLF_SERIAL_POSE_LEN;
    case PQLF_SERIAL_COMMAND:
    case PQLF_SERIAL_STATUS:
        return PQLF_SERIAL_COMMAND_LEN;
    default:
        return 0u;
    }
}

/* authenticate_frame (controller/codecs/serial_codec.py): PQLF_REJECT_NONE when a keyed link's frame is
 * a secured frame of a known type, of its secured length, whose MAC verifies. */
static pqlf_reject authenticate(const pqlf_state *s, const stream *b, uint8_t raw, uint32_t length)
{
    uint32_t plain_length = plain_length_of((uint8_t)(raw & ~PQLF_SECOC_SERIAL_BIT));
    if (plain_length == 0u) {
        return PQLF_REJECT_UNKNOWN_TYPE;
    }
    if (!(raw & PQLF_SECOC_SERIAL_BIT)) {
        return PQLF_REJECT_UNAUTHENTICATED;
    }
    if (length != plain_length + PQLF_SECOC_SERIAL_EXTRA) {
        return PQLF_REJECT_LENGTH;
    }
    return mac_ok(s, b, length) ? PQLF_REJECT_NONE : PQLF_REJECT_MAC;
}

/* decode_sensor_frame + the SEQ check of SerialLink._decode: PQLF_REJECT_NONE when taken, else the rejection.
 * With a key the frame is authenticated first (authenticate); then, as on a plain link: our own type,
 * an unknown type, the type's length, the fields and the freshness (SEQ, or a secured frame's whole FV). */
static pqlf_reject take_serial_frame(pqlf_state *s, const stream *b, uint32_t length, int64_t tick)
{
    uint8_t raw = at(b, AT_TYPE);
    uint8_t type = s->keyed ? (uint8_t)(raw & ~PQLF_SECOC_SERIAL_BIT) : raw;
    uint32_t plain_length = type == PQLF_SERIAL_SONAR ? PQLF_SERIAL_SONAR_LEN : PQLF_SERIAL_POSE_LEN;
    uint8_t flags;
    int32_t heading;
    pqlf_reject reason;
    pqlf_counter *track;
    if (s->keyed) {
        reason = authenticate(s, b, raw, length);
        if (reason != PQLF_REJECT_NONE) {
            return reason;
        }
        length -= PQLF_SECOC_SERIAL_EXTRA;
    }
    if (type == PQLF_SERIAL_COMMAND || type == PQLF_SERIAL_STATUS) {
        return PQLF_REJECT_UNEXPECTED_TYPE;
    }
    if (type != PQLF_SERIAL_SONAR && type != PQLF_SERIAL_POSE) {
        return PQLF_REJECT_UNKNOWN_TYPE;
    }
    if (length != plain_length) {
        return PQLF_REJECT_LENGTH;
    }
    flags = at(b, HEADER_LEN + POSE_FLAGS);
    heading = type == PQLF_SERIAL_POSE ? le16s(b, HEADER_LEN + POSE_HEADING) : 0;
    if (type == PQLF_SERIAL_POSE && ((flags & ~(PQLF_SERIAL_POSE_POSITION | PQLF_SERIAL_POSE_HEADING)) || !flags)) {
        return PQLF_REJECT_FIELD;
    }
    if (heading < -PQLF_SERIAL_HEADING_LIMIT || heading > PQLF_SERIAL_HEADING_LIMIT) {
        return PQLF_REJECT_RANGE;
    }
    track = &s->seq[type == PQLF_SERIAL_POSE ? 1 : 0];
    reason = s->keyed ? pqlf_i_fv_check(track, frame_fv(b, plain_length), s->rx_ticks)
                      : pqlf_i_counter_check(track, at(b, AT_SEQ), s->rx_ticks);
    if (reason != PQLF_REJECT_NONE) {
        return seq_reason(reason);
    }
    if (type == PQLF_SERIAL_SONAR) {
        uint16_t ranges[PQLF_N_RANGES];
        ranges[0] = (uint16_t)le16s(b, HEADER_LEN + SONAR_LEFT);
        ranges[1] = (uint16_t)le16s(b, HEADER_LEN + SONAR_FRONT);
        ranges[2] = (uint16_t)le16s(b, HEADER_LEN + SONAR_RIGHT);
        pqlf_i_take_ranges(s, ranges, tick);
        return PQLF_REJECT_NONE;
    }
    if (flags & PQLF_SERIAL_POSE_POSITION) {
        pqlf_i_take_position(s, le32s(b, HEADER_LEN + POSE_NORTH), le32s(b, HEADER_LEN + POSE_EAST), tick);
    }
    if (flags & PQLF_SERIAL_POSE_HEADING) {
        pqlf_i_take_heading(s, heading, tick);
    }
    return PQLF_REJECT_NONE;
}

static void count(pqlf_state *s, pqlf_reject reason)
{
    if (reason != PQLF_REJECT_NONE) {
        pqlf_i_reject(s, reason);
    }
}

/* BinaryDeframer._resync_on_complete_frame: true when a complete good frame after a cut header wins. */
static bool resync_on_complete(pqlf_state *s, stream *b)
{
    uint32_t n = remaining(b);
    int64_t r = find_sync(b, 2, n);
    while (r > 0) {
        uint32_t at_r = (uint32_t)r;
        if (n - at_r >= HEADER_LEN + CRC_LEN && at(b, at_r + AT_LEN) <= max_payload(s)) {
            uint32_t total = HEADER_LEN + at(b, at_r + AT_LEN) + CRC_LEN;
            if (at_r + total <= n && crc_ok(b, at_r, total)) {
                count(s, PQLF_REJECT_TRUNCATED);
                b->pos += at_r;
                return true;
            }
        }
        r = find_sync(b, at_r + 1, n);
    }
    return false;
}

/* BinaryDeframer._step: consume one item; false when more bytes are needed. */
static bool deframe_step(pqlf_state *s, stream *b, int64_t tick)
{
    int64_t start = find_sync(b, 0, remaining(b));
    int64_t resync;
    uint32_t n;
    uint32_t length;
    uint32_t total;
    if (start < 0) {
        uint32_t keep = remaining(b) > 0 && at(b, remaining(b) - 1) == PQLF_SERIAL_SYNC0 ? 1u : 0u;
        if (remaining(b) > keep) {
            count(s, PQLF_REJECT_GARBAGE);
            b->pos += remaining(b) - keep;
        }
        return false;
    }
    if (start > 0) {
        count(s, PQLF_REJECT_GARBAGE);
        b->pos += (uint32_t)start;
    }
    n = remaining(b);
    if (n < AT_LEN + 1) {
        return false;
    }
    length = at(b, AT_LEN);
    if (length > max_payload(s)) {
        if (length == PQLF_SERIAL_SYNC0 && n < AT_LEN + 2) {
            return false; /* maybe a new sync: wait for its second byte */
        }
        count(s, length == PQLF_SERIAL_SYNC0 && at(b, AT_LEN + 1) == PQLF_SERIAL_SYNC1 ? PQLF_REJECT_TRUNCATED
                                                                                       : PQLF_REJECT_LENGTH);
        b->pos += 2; /* past the sync */
        return true;
    }
    total = HEADER_LEN + length + CRC_LEN;
    if (n < total) {
        return resync_on_complete(s, b);
    }
    if (crc_ok(b, 0, total)) {
        pqlf_reject reason = take_serial_frame(s, b, length, tick);
        count(s, reason);
        s->accepted += reason == PQLF_REJECT_NONE;
        b->pos += total;
        return true;
    }
    resync = find_sync(b, 2, total + 1); /* a sync starting inside this frame */
    if (resync > 0) {
        count(s, PQLF_REJECT_TRUNCATED);
        b->pos += (uint32_t)resync;
        return true;
    }
    count(s, PQLF_REJECT_CHECKSUM);
    b->pos += at(b, total - 1) == PQLF_SERIAL_SYNC0 && n == total ? total - 1 : total;
    return true;
}

/* BinaryDeframer.feed: every item of held + input, then keep the rest; an empty feed flushes. */
static void feed(pqlf_state *s, const uint8_t *bytes_in, uint32_t n, int64_t tick)
{
    stream b;
    uint8_t rest[PQLF_SERIAL_SEC_MAX_FRAME];
    uint32_t keep;
    uint32_t i;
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
    keep = remaining(&b); /* the start of one frame: always below PQLF_SERIAL_SEC_MAX_FRAME */
    keep = keep > PQLF_SERIAL_SEC_MAX_FRAME ? PQLF_SERIAL_SEC_MAX_FRAME : keep;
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

/* A frame out; with a key the secured one: TYPE | PQLF_SECOC_SERIAL_BIT, SEQ the FV's low byte, the
 * payload followed by the FV's upper bytes and CMAC_8 over LEN .. FV high. */
static uint32_t put_frame(const pqlf_state *s, uint8_t *out, uint8_t type, const uint8_t *payload, int64_t tick)
{
    uint16_t crc = 0xFFFFu;
    uint32_t i;
    uint32_t plain = PQLF_SERIAL_COMMAND_LEN; /* = PQLF_SERIAL_STATUS_LEN (the generator checks) */
    uint32_t len = plain + (s->keyed ? PQLF_SECOC_SERIAL_EXTRA : 0u);
    out[0] = PQLF_SERIAL_SYNC0;
    out[1] = PQLF_SERIAL_SYNC1;
    out[AT_LEN] = (uint8_t)len;
    out[AT_TYPE] = s->keyed ? (uint8_t)(type | PQLF_SECOC_SERIAL_BIT) : type;
    out[AT_SEQ] = pqlf_i_counter_byte(s, tick);
    memcpy(out + HEADER_LEN, payload, plain);
    if (s->keyed) {
        uint8_t tag[PQLF_CMAC_TAG_BYTES];
        uint32_t signed_n = SIGNED_HEADER + plain + PQLF_SECOC_FV_HIGH_BYTES;
        pqlf_i_put_fv_high(out + HEADER_LEN + plain, s->tx_fv);
        pqlf_cmac(&s->mac, out + AT_LEN, signed_n, tag);
        memcpy(out + AT_LEN + signed_n, tag, PQLF_SECOC_SERIAL_MAC_BYTES);
    }
    for (i = AT_LEN; i < HEADER_LEN + len; ++i) {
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
    uint32_t frame = s->keyed ? PQLF_SERIAL_SEC_OUT_BYTES / 2 : PQLF_SERIAL_OUT_BYTES / 2;
    pqlf_i_begin(s, d);
    feed(s, bytes_in, n, now_tick);
    pqlf_i_decide(s, now_tick, d);
    if (cap < frame) {
        pqlf_i_advance_fv(s);
        return 0;
    }
    payload[OUT_MODE] = d->mode;
    payload[OUT_CLASS_OR_FAULTS] = d->class_id;
    put16(payload + OUT_STEERING_OR_REJECTED, (uint32_t)d->steering_cdeg);
    put16(payload + OUT_SPEED_OR_LONG_LOOPS, (uint32_t)d->speed_mmps);
    put_tick(payload + OUT_TICK, now_tick);
    written = put_frame(s, out, PQLF_SERIAL_COMMAND, payload, now_tick);
    if (pqlf_i_status_due(s, now_tick) && cap >= 2 * frame) {
        payload[OUT_MODE] = d->mode;
        payload[OUT_CLASS_OR_FAULTS] = pqlf_i_status_faults(s, d);
        put16(payload + OUT_STEERING_OR_REJECTED, pqlf_i_saturate16(s->rejected_total));
        put16(payload + OUT_SPEED_OR_LONG_LOOPS, pqlf_i_saturate16(s->long_loops));
        /* the tick at OUT_TICK is the command's */
        written += put_frame(s, out + written, PQLF_SERIAL_STATUS, payload, now_tick);
    }
    pqlf_i_advance_fv(s);
    return written;
}
#endif /* PQLF_CONTROLLER_NO_SERIAL */
