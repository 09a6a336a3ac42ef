/* SPDX-License-Identifier: MIT */
/*
 * pqlf_controller.c - one Controller.tick in C99 integer arithmetic (see pqlf_controller.h).
 *
 * Each function names the Python it mirrors; the equivalence tests in tests/firmware hold the two
 * byte-identical. Divisions and shifts work on non-negative values only, so nothing depends on
 * the implementation-defined rounding of negative operands.
 */
#include <stdbool.h>
#include <string.h>

#define PQLF_CONTROLLER_IMPLEMENTATION
#include "pqlf_controller.h"
#include "pqlf_controller_internal.h"
#include "pqlf_dbc.h"

#ifdef PQLF_CONTROLLER_KERNEL
#include "pqlf_infer.h"
#endif

/* A measuring harness may define PQLF_STAGE_MARK(n) to time where a tick's instructions go (n = 1 ends the
 * frame and sensor checks, 2 the goal geometry, 3 the policy, 4 the executor; the output frames follow).
 * It expands to nothing otherwise. */
#ifndef PQLF_STAGE_MARK
#define PQLF_STAGE_MARK(n) ((void)0)
#endif

#define NEVER (-((int64_t)1 << 62)) /* tick of a sensor never heard from */
#define TAU_UNITS (2 * PQLF_PI_UNITS)
#define MODULUS 256 /* the alive counter's (and serial sequence number's) range */
#define HALF (MODULUS / 2)
#define COUNTER_MASK (MODULUS - 1)
#define ALIVE_BYTE 6               /* controller/pqlf.dbc: every frame's AliveCounter ... */
#define CRC_BYTE 7                 /* ... and Checksum (over the id and bytes 0..6) */
#define FV_HIGH_BYTE 8             /* a secured CAN frame's FreshnessHigh (bytes 8..10) ... */
#define MAC_BYTE 11                /* ... and Mac (bytes 11..15) over the id and bytes 0..10 */
#define ID_BYTES 2                 /* the id in the MAC's message: 2 bytes LE */
#define FV_HALF ((int64_t)1 << 31) /* a secured FV's half window (modulus 2^32) */
#define RATIO_BITS 16              /* atan_ratio: num/den in 16-bit fixed point ... */
#define FRAC_BITS 8                /* ... of which the low 8 interpolate between table steps */
#define FRAC_MASK ((1u << FRAC_BITS) - 1u)
#define MRAD_PER_RAD 1000
#define CM_PER_M 100
/* table_class: the blocked pattern's bits (pqlf_class_by_bits in pqlf_controller_config.h) */
#define BLOCKED_LEFT 4
#define BLOCKED_FRONT 2
#define BLOCKED_RIGHT 1

/* What a received CAN frame is: one of the sensor frames (the index of its alive counter), one the
 * controller sends itself, or one the DBC does not define. */
typedef enum {
    SENSOR_SONAR,
    SENSOR_POSITION,
    SENSOR_HEADING,
    FRAME_OUR_OWN,
    FRAME_UNKNOWN
} frame_kind;

/* --- integer geometry (controller/goal.py) --------------------------------------------------- */

static int64_t abs64(int64_t v) { return v < 0 ? -v : v; }

/* div_round: numerator / denominator (> 0), rounded half away from zero, for |numerator| +
 * denominator / 2 < 2^32 (every caller's: a bearing in cdeg or mrad, a distance within the position
 * limits in cm). floor((2|n| + d) / 2d) = floor((|n| + floor(d / 2)) / d) for any d > 0, in 32-bit
 * division: no 64-bit division (libgcc's, 0.9 KiB on a Cortex-M) in the image. */
static int32_t div_round(int64_t numerator, uint32_t denominator)
{
    uint32_t magnitude = (uint32_t)abs64(numerator);
    int32_t q = (int32_t)((magnitude + denominator / 2u) / denominator);
    return numerator < 0 ? -q : q;
}

/* wrap_units: to (-PI_UNITS, PI_UNITS]. */
static int32_t wrap_units(int32_t angle)
{
    int32_t r = angle % TAU_UNITS;
    if (r < 0) {
        r += TAU_UNITS;
    }
    return r > PQLF_PI_UNITS ? r - TAU_UNITS : r;
}

/* _atan_ratio: atan(num/den) for 0 <= num <= den, 0 < den < 2^24 (positions and the goal within
 * +/-PQLF_POSITION_LIMIT_MM: differences below 2^24). floor(num * 2^16 / den) in two 32-bit
 * divisions of 8 bits each: q1 = floor(num * 2^8 / den), then the remainder's next 8 bits. */
static int32_t atan_ratio(uint32_t num, uint32_t den)
{
    uint32_t scaled = num << (RATIO_BITS / 2);
    uint32_t high = scaled / den;
    uint32_t ratio = (high << (RATIO_BITS / 2)) | (((scaled % den) << (RATIO_BITS / 2)) / den);
    uint32_t index = ratio >> FRAC_BITS;
    uint32_t frac = ratio & FRAC_MASK;
    int32_t low;
    if (index == PQLF_ATAN_STEPS) {
        return pqlf_atan_table[PQLF_ATAN_STEPS];
    }
    low = pqlf_atan_table[index];
    return low +
           (int32_t)(((uint32_t)(pqlf_atan_table[index + 1] - low) * frac + (1u << (FRAC_BITS - 1))) >> FRAC_BITS);
}

/* atan2_units. */
static int32_t atan2_units(int64_t y, int64_t x)
{
    uint32_t ay = (uint32_t)abs64(y);
    uint32_t ax = (uint32_t)abs64(x);
    int32_t angle;
    if (ay == 0 && ax == 0) {
        return 0;
    }
    angle = ay <= ax ? atan_ratio(ay, ax) : PQLF_PI_UNITS / 2 - atan_ratio(ax, ay);
    if (x < 0) {
        angle = PQLF_PI_UNITS - angle;
    }
    return y < 0 ? -angle : angle;
}

/* math.isqrt of a 64-bit value, bit by bit. */
static uint32_t isqrt64(uint64_t v)
{
    uint64_t root = 0;
    uint64_t bit = (uint64_t)1 << 62; /* the highest power of 4 in 64 bits */
    while (bit > v) {
        bit >>= 2;
    }
    while (bit) {
        if (v >= root + bit) {
            v -= root + bit;
            root = (root >> 1) + bit;
        } else {
            root >>= 1;
        }
        bit >>= 2;
    }
    return (uint32_t)root;
}

#ifndef PQLF_CONTROLLER_NO_CAN
/* --- frames --------------------------------------------------------------------------------- */

/* One byte into the CRC-8 register, a nibble at a time: a 16-byte table instead of 256 (flash). */
static uint8_t crc8_byte(uint8_t crc, uint8_t byte)
{
    crc = (uint8_t)(crc ^ byte);
    crc = (uint8_t)((uint8_t)(crc << 4) ^ pqlf_crc8_nibble[crc >> 4]);
    return (uint8_t)((uint8_t)(crc << 4) ^ pqlf_crc8_nibble[crc >> 4]);
}

static uint8_t crc8(uint32_t frame_id, const uint8_t *data)
{
    uint8_t crc = 0xFFu;
    uint32_t i;
    crc = crc8_byte(crc, (uint8_t)(frame_id & 0xFFu));
    crc = crc8_byte(crc, (uint8_t)(frame_id >> 8));
    for (i = 0; i < CRC_BYTE; ++i) {
        crc = crc8_byte(crc, data[i]);
    }
    return (uint8_t)(crc ^ 0xFFu);
}

/* The secured frame's MAC message: its id (2 bytes LE), then bytes 0..10 (signals, counter, CRC, FV high). */
static void mac_message(uint32_t frame_id, const uint8_t *data, uint8_t message[ID_BYTES + MAC_BYTE])
{
    message[0] = (uint8_t)(frame_id & 0xFFu);
    message[1] = (uint8_t)((frame_id >> 8) & 0xFFu);
    memcpy(message + ID_BYTES, data, MAC_BYTE);
}

/* A frame out: the id, DLC and CRC; with a key the secured id, FD, the FV's upper bytes and the MAC. */
static void finish_frame(const pqlf_state *s, pqlf_can_frame *frame, uint32_t plain_id)
{
    uint32_t frame_id = s->keyed ? plain_id + PQLF_SECOC_ID_OFFSET : plain_id;
    frame->id = frame_id;
    frame->flags = s->keyed ? PQLF_FRAME_FD : 0;
    frame->dlc = s->keyed ? PQLF_SECOC_CAN_FD_BYTES : PQLF_CAN_MAX_DLC;
    if (s->keyed) {
        pqlf_i_put_fv_high(frame->data + FV_HIGH_BYTE, s->tx_fv);
    }
    frame->data[CRC_BYTE] = crc8(frame_id, frame->data);
    if (s->keyed) {
        uint8_t message[ID_BYTES + MAC_BYTE];
        uint8_t tag[PQLF_CMAC_TAG_BYTES];
        mac_message(frame_id, frame->data, message);
        pqlf_cmac(&s->mac, message, sizeof message, tag);
        memcpy(frame->data + MAC_BYTE, tag, PQLF_SECOC_CAN_MAC_BYTES);
    }
}
#endif /* PQLF_CONTROLLER_NO_CAN */

/* --- the alive counter (CounterCheck.check, _fault, _confirms) ----------------------------------- */

/* CounterCheck._fault for a counter of half window `half` (HALF; FV_HALF for a secured FV). */
static pqlf_reject counter_fault(const pqlf_counter *t, int64_t step, int64_t now, int64_t half)
{
    if (now - t->due >= half) {
        return PQLF_REJECT_ALIVE_LATE;
    }
    if (step >= half) {
        return PQLF_REJECT_ALIVE_BACKWARDS;
    }
    if (now - (t->due + step) > PQLF_LATE_TICKS) {
        return PQLF_REJECT_ALIVE_LATE;
    }
    return PQLF_REJECT_NONE;
}

/* Whether a value the counter rejected confirms a new run (enough in a row: then it is accepted). */
static bool counter_confirms(pqlf_counter *t, int32_t value, int64_t now, pqlf_reject reason)
{
    int32_t step = (value - t->base) & COUNTER_MASK;
    int64_t lag = now - (t->base_at + step);
    if (t->run && step > 0 && step < HALF && lag >= 0 && lag <= PQLF_LATE_TICKS) {
        t->run += 1;
        t->base_at += step;
    } else {
        t->run = 1;
        t->base_backwards = reason == PQLF_REJECT_ALIVE_BACKWARDS;
        t->base_at = now;
    }
    t->base = value;
    if (t->run < PQLF_CONFIRM_FRAMES) {
        return false;
    }
    t->last = (uint32_t)value;
    t->due = now;
    t->run = 0;
    return true;
}

/* The first value of a track is taken as it comes (true); false when the track has one already. */
static bool counter_first(pqlf_counter *t, uint32_t value, int64_t now)
{
    if (t->present) {
        return false;
    }
    memset(t, 0, sizeof *t);
    t->present = true;
    t->last = value;
    t->due = now;
    return true;
}

/* An accepted value `step` counts after the last: it moves the reference, on the old schedule. */
static void counter_accept(pqlf_counter *t, uint32_t value, int64_t step, int64_t now)
{
    t->last = value;
    t->due = now < t->due + step ? now : t->due + step;
    t->run = 0;
}

pqlf_reject pqlf_i_counter_check(pqlf_counter *t, int32_t value, int64_t now)
{
    int32_t step;
    pqlf_reject reason;
    if (counter_first(t, (uint32_t)value, now)) {
        return PQLF_REJECT_NONE;
    }
    step = (int32_t)(((uint32_t)value - t->last) & COUNTER_MASK);
    if (step == 0) {
        return PQLF_REJECT_ALIVE_REPEAT;
    }
    reason = counter_fault(t, step, now, HALF);
    if (reason == PQLF_REJECT_NONE) {
        counter_accept(t, (uint32_t)value, step, now);
        return PQLF_REJECT_NONE;
    }
    return counter_confirms(t, value, now, reason) ? PQLF_REJECT_NONE : reason;
}

pqlf_reject pqlf_i_fv_check(pqlf_counter *t, uint32_t fv, int64_t now)
{
    uint32_t step;
    pqlf_reject reason;
    if (counter_first(t, fv, now)) {
        return PQLF_REJECT_NONE;
    }
    step = fv - t->last; /* modulo 2^32 */
    if (step == 0u) {
        return PQLF_REJECT_ALIVE_REPEAT;
    }
    reason = counter_fault(t, (int64_t)step, now, FV_HALF);
    if (reason == PQLF_REJECT_NONE) {
        counter_accept(t, fv, (int64_t)step, now);
    }
    return reason; /* no confirming run: a secured receiver never adopts a new base */
}

uint32_t pqlf_i_fv_of(uint8_t low, const uint8_t high[PQLF_SECOC_FV_HIGH_BYTES])
{
    return (uint32_t)low | ((uint32_t)high[0] << 8) | ((uint32_t)high[1] << 16) | ((uint32_t)high[2] << 24);
}

void pqlf_i_put_fv_high(uint8_t high[PQLF_SECOC_FV_HIGH_BYTES], uint32_t fv)
{
    high[0] = (uint8_t)((fv >> 8) & 0xFFu);
    high[1] = (uint8_t)((fv >> 16) & 0xFFu);
    high[2] = (uint8_t)((fv >> 24) & 0xFFu);
}

uint8_t pqlf_i_counter_byte(const pqlf_state *s, int64_t tick)
{
    return s->keyed ? (uint8_t)(s->tx_fv & COUNTER_MASK) : (uint8_t)(tick & COUNTER_MASK);
}

void pqlf_i_advance_fv(pqlf_state *s)
{
    if (s->keyed) {
        s->tx_fv += 1u; /* wraps after 2^32 steps (13.6 years at 10 Hz): rotate the key long before */
    }
}

/* --- the sensor state (SensorState._take_*) --------------------------------------------------- */

void pqlf_i_take_ranges(pqlf_state *s, const uint16_t values[PQLF_N_RANGES], int64_t tick)
{
    uint32_t i;
    for (i = 0; i < PQLF_N_RANGES; ++i) {
        s->range_cm[i] = values[i];
        s->range_tick[i] = tick;
        s->range_ok[i] = values[i] != PQLF_RANGE_INVALID && values[i] >= s->config.min_range_cm &&
                         values[i] <= s->config.max_range_cm;
        /* a sonar reports anything nearer than its floor as the floor: "this near or nearer", blocked */
        if (s->range_ok[i] && values[i] <= s->config.sonar_floor_cm) {
            s->range_cm[i] = 0;
        }
    }
}

void pqlf_i_take_position(pqlf_state *s, int32_t north, int32_t east, int64_t tick)
{
    const pqlf_config *c = &s->config;
    bool ok;
    s->position_tick = tick;
    s->position_known = abs64(north) <= PQLF_POSITION_LIMIT_MM && abs64(east) <= PQLF_POSITION_LIMIT_MM;
    s->position_mm[0] = north;
    s->position_mm[1] = east;
    ok = s->position_known && north >= c->workspace_mm[0] && north <= c->workspace_mm[1] &&
         east >= c->workspace_mm[2] && east <= c->workspace_mm[3];
    if (ok && s->has_good) {
        int64_t dt = tick - s->good_tick < 1 ? 1 : tick - s->good_tick;
        int64_t allowed = PQLF_JUMP_CAP_MM;
        int64_t dn = (int64_t)north - s->good_mm[0];
        int64_t de = (int64_t)east - s->good_mm[1];
        if (c->jump_step_mm == 0 || dt <= PQLF_JUMP_CAP_MM / c->jump_step_mm) { /* else saturated anyway */
            allowed = c->jump_step_mm * dt + c->jump_margin_mm;
            allowed = allowed > PQLF_JUMP_CAP_MM ? PQLF_JUMP_CAP_MM : allowed;
        }
        ok = dn * dn + de * de <= allowed * allowed;
    }
    s->position_ok = ok;
    if (ok) {
        s->has_good = true;
        s->good_mm[0] = north;
        s->good_mm[1] = east;
        s->good_tick = tick;
    }
}

void pqlf_i_take_heading(pqlf_state *s, int32_t raw, int64_t tick)
{
    s->heading = wrap_units(raw);
    s->heading_tick = tick;
    s->heading_ok = true;
}

#ifndef PQLF_CONTROLLER_NO_CAN
/* --- one frame (CanSensorDecoder.decode, then SensorState.update) --------------------------------- */

static frame_kind kind_of(uint32_t frame_id)
{
    switch (frame_id) {
    case PQLF_DBC_SONAR_RANGES_FRAME_ID:
        return SENSOR_SONAR;
    case PQLF_DBC_POSITION_FRAME_ID:
        return SENSOR_POSITION;
    case PQLF_DBC_HEADING_FRAME_ID:
        return SENSOR_HEADING;
    case PQLF_DBC_STEERING_CMD_FRAME_ID:
    case PQLF_DBC_CONTROLLER_STATUS_FRAME_ID:
        return FRAME_OUR_OWN;
    default:
        return FRAME_UNKNOWN;
    }
}

/* The frame's kind; with a key the secured ids (plain + PQLF_SECOC_ID_OFFSET) too, *secured then set. */
static frame_kind classify(const pqlf_state *s, const pqlf_can_frame *f, bool *secured)
{
    frame_kind kind;
    *secured = false;
    if (f->flags & PQLF_FRAME_EXTENDED) {
        return FRAME_UNKNOWN;
    }
    kind = kind_of(f->id);
    if (kind == FRAME_UNKNOWN && s->keyed && f->id >= PQLF_SECOC_ID_OFFSET) {
        kind = kind_of(f->id - PQLF_SECOC_ID_OFFSET);
        *secured = kind != FRAME_UNKNOWN;
    }
    return kind;
}

/* Whether a secured frame's MAC verifies under the state's key. */
static bool mac_ok(const pqlf_state *s, const pqlf_can_frame *f)
{
    uint8_t message[ID_BYTES + MAC_BYTE];
    mac_message(f->id, f->data, message);
    return pqlf_cmac_verify(&s->mac, message, sizeof message, f->data + MAC_BYTE, PQLF_SECOC_CAN_MAC_BYTES);
}

/* PQLF_REJECT_NONE when the frame passes its checks (the reading then taken), else why it was rejected.
 * In order: flags, id, DLC, CRC; with a key: a plain frame, the MAC; then our own frame, the fields and
 * the freshness (the alive counter, or a secured frame's whole FV), as controller/codecs/can_codec.py. */
static pqlf_reject take_frame(pqlf_state *s, const pqlf_can_frame *f, int64_t tick)
{
    struct pqlf_dbc_sonar_ranges_t sonar;
    struct pqlf_dbc_position_t position;
    struct pqlf_dbc_heading_t heading;
    frame_kind kind;
    pqlf_reject reason;
    bool secured;
    if (f->flags & PQLF_FRAME_ERROR) {
        return PQLF_REJECT_ERROR_FRAME;
    }
    if (f->flags & PQLF_FRAME_REMOTE) {
        return PQLF_REJECT_REMOTE;
    }
    kind = classify(s, f, &secured);
    if (kind == FRAME_UNKNOWN) {
        return PQLF_REJECT_UNKNOWN_ID;
    }
    if (f->dlc != (secured ? PQLF_SECOC_CAN_FD_BYTES : PQLF_CAN_MAX_DLC)) {
        return PQLF_REJECT_DLC;
    }
    if (f->data[CRC_BYTE] != crc8(f->id, f->data)) {
        return PQLF_REJECT_CHECKSUM;
    }
    if (s->keyed && !secured) {
        return PQLF_REJECT_UNAUTHENTICATED;
    }
    if (secured && !mac_ok(s, f)) {
        return PQLF_REJECT_MAC;
    }
    if (kind == FRAME_OUR_OWN) {
        return PQLF_REJECT_UNEXPECTED_TYPE;
    }
    if (kind == SENSOR_HEADING) {
        pqlf_dbc_heading_unpack(&heading, f->data, PQLF_CAN_MAX_DLC);
        if (heading.heading < PQLF_HEADING_RAW_MIN || heading.heading > PQLF_HEADING_RAW_MAX) {
            return PQLF_REJECT_RANGE;
        }
    }
    reason = secured ? pqlf_i_fv_check(&s->alive[kind], pqlf_i_fv_of(f->data[ALIVE_BYTE], f->data + FV_HIGH_BYTE),
                                       s->rx_ticks)
                     : pqlf_i_counter_check(&s->alive[kind], f->data[ALIVE_BYTE], s->rx_ticks);
    if (reason != PQLF_REJECT_NONE) {
        return reason;
    }
    if (kind == SENSOR_SONAR) {
        uint16_t ranges[PQLF_N_RANGES];
        pqlf_dbc_sonar_ranges_unpack(&sonar, f->data, PQLF_CAN_MAX_DLC);
        ranges[0] = sonar.left;
        ranges[1] = sonar.front;
        ranges[2] = sonar.right;
        pqlf_i_take_ranges(s, ranges, tick);
    } else if (kind == SENSOR_POSITION) {
        pqlf_dbc_position_unpack(&position, f->data, PQLF_CAN_MAX_DLC);
        pqlf_i_take_position(s, position.north, position.east, tick);
    } else {
        pqlf_i_take_heading(s, heading.heading, tick);
    }
    return PQLF_REJECT_NONE;
}
#endif /* PQLF_CONTROLLER_NO_CAN */

/* --- the verdict (SensorState.evaluate, loop._faults) ----------------------------------------- */

static bool usable(int64_t received, bool ok, int64_t tick, int32_t stale)
{
    return received != NEVER && tick - received < stale && ok;
}

/* The fault bits of every reason to stop; 0 when the data may be used. */
static uint8_t evaluate(const pqlf_state *s, int64_t tick)
{
    const pqlf_config *c = &s->config;
    uint8_t faults = 0;
    uint32_t i;
    for (i = 0; i < PQLF_N_RANGES; ++i) {
        if (!usable(s->range_tick[i], s->range_ok[i], tick, c->stale_ticks)) {
            faults |= PQLF_FAULT_SONAR;
        }
    }
    if (c->require_position && !usable(s->position_tick, s->position_ok, tick, c->stale_ticks)) {
        faults |= PQLF_FAULT_POSITION;
    }
    if (c->require_heading && !usable(s->heading_tick, s->heading_ok, tick, c->stale_ticks)) {
        faults |= PQLF_FAULT_HEADING;
    }
    return faults;
}

/* --- deciding (Controller._step) ---------------------------------------------------------------- */

/* Controller._goal_geometry: true with (E mm, relative bearing) when position and heading are usable. */
static bool goal_geometry(const pqlf_state *s, int64_t tick, int32_t *distance, int32_t *bearing)
{
    const pqlf_config *c = &s->config;
    int64_t dn;
    int64_t de;
    if (!s->position_known || s->heading_tick == NEVER || s->position_tick == NEVER) {
        return false;
    }
    if (!(c->require_position && c->require_heading) &&
        !(usable(s->position_tick, s->position_ok, tick, c->stale_ticks) &&
          usable(s->heading_tick, s->heading_ok, tick, c->stale_ticks))) {
        return false;
    }
    dn = (int64_t)s->config.goal_mm[0] - s->position_mm[0];
    de = (int64_t)s->config.goal_mm[1] - s->position_mm[1];
    *distance = (int32_t)isqrt64((uint64_t)(dn * dn + de * de));
    *bearing = wrap_units(atan2_units(de, dn) - s->heading);
    return true;
}

/* The steering table's class of the blocked pattern (controller/steering.py). */
static uint8_t table_class(const pqlf_state *s)
{
    int32_t t = s->config.threshold_cm;
    uint32_t bits = (s->range_cm[0] < t ? BLOCKED_LEFT : 0) | (s->range_cm[1] < t ? BLOCKED_FRONT : 0) |
                    (s->range_cm[2] < t ? BLOCKED_RIGHT : 0);
    return pqlf_class_by_bits[bits];
}

#if defined(PQLF_CONTROLLER_KERNEL) && PQLF_N_INPUTS != 3 && !PQLF_HAS_GOAL_INPUTS
#error "the step runs a kernel of the three ranges (pqlf_classify_cm) or of ranges + goal (pqlf_classify_goal)"
#endif

void pqlf_i_goal_inputs(bool known, int32_t bearing, int32_t distance, int32_t *bearing_mrad, int32_t *distance_cm)
{
    *bearing_mrad = known ? div_round((int64_t)bearing * MRAD_PER_RAD, PQLF_ANGLE_PER_RAD) : 0;
    *distance_cm = known ? div_round((int64_t)distance * CM_PER_M, PQLF_MM_PER_M) : 0;
}

/* FixedPointPolicy.decide: the kernel's class, or the table's. A Q-network of the goal too gets
 * the integer geometry in its units (pqlf_i_goal_inputs). */
static uint8_t policy_class(const pqlf_state *s, uint8_t table, bool known, int32_t bearing, int32_t distance)
{
#ifdef PQLF_CONTROLLER_KERNEL
    if (s->config.use_kernel) {
#if PQLF_HAS_GOAL_INPUTS
        int32_t mrad;
        int32_t cm;
        pqlf_i_goal_inputs(known, bearing, distance, &mrad, &cm);
        return pqlf_classify_goal(s->range_cm[0], s->range_cm[1], s->range_cm[2], mrad, cm);
#else
        (void)known;
        (void)bearing;
        (void)distance;
        return pqlf_classify_cm(s->range_cm[0], s->range_cm[1], s->range_cm[2]);
#endif
    }
#endif
    (void)s;
    (void)known;
    (void)bearing;
    (void)distance;
    return table;
}

/* centring_cdeg (controller/execute.py): the corridor class steers toward the wider side. */
static int32_t centring_cdeg(const uint16_t range_cm[3], const pqlf_config *c)
{
    int32_t span = c->centring_range_cm;
    int32_t left = range_cm[0] < span ? (int32_t)range_cm[0] : span;
    int32_t right = range_cm[2] < span ? (int32_t)range_cm[2] : span;
    int32_t steering = c->centring_cdeg_per_cm * (right - left);
    if (steering > c->centring_max_cdeg) {
        return c->centring_max_cdeg;
    }
    return steering < -c->centring_max_cdeg ? -c->centring_max_cdeg : steering;
}

/* execute_class (controller/execute.py). */
static void execute(const pqlf_state *s, uint8_t class_id, int32_t bearing, pqlf_decision *d)
{
    const pqlf_config *c = &s->config;
    if (class_id == 0) {
        int32_t target = div_round((int64_t)bearing * PQLF_CDEG_PER_PI, PQLF_PI_UNITS);
        int32_t prev = s->previous_cdeg;
        if (c->step_cdeg >= 0 && target > prev + c->step_cdeg) {
            target = prev + c->step_cdeg;
        } else if (c->step_cdeg >= 0 && target < prev - c->step_cdeg) {
            target = prev - c->step_cdeg;
        }
        d->steering_cdeg = target;
        d->speed_mmps = c->forward_mmps;
        return;
    }
    d->steering_cdeg = pqlf_class_cdeg[class_id];
    if (d->steering_cdeg) {
        d->speed_mmps = c->turn_mmps;
        return;
    }
    d->steering_cdeg = centring_cdeg(s->range_cm, c);
    d->speed_mmps = c->avoid_mmps;
}

static void decide(pqlf_state *s, int64_t tick, pqlf_decision *d)
{
    int32_t distance = -1;
    int32_t bearing = 0;
    bool known;
    uint8_t table;
    uint8_t chosen;
    d->faults = evaluate(s, tick);
    PQLF_STAGE_MARK(1);
    if (d->faults) {
        s->stop_ticks += 1;
        return;
    }
    known = goal_geometry(s, tick, &distance, &bearing);
    d->distance_mm = distance;
    d->bearing = known ? bearing : 0;
    if (known && distance < s->config.arrival_mm) {
        s->arrived = true;
    }
    PQLF_STAGE_MARK(2);
    if (s->arrived) {
        d->mode = PQLF_MODE_ARRIVED;
        return;
    }
    table = table_class(s);
    chosen = policy_class(s, table, known, bearing, distance);
    d->policy_class = (int8_t)chosen;
    if (chosen >= PQLF_NUM_CLASSES) {
        chosen = table;
    }
    if (s->config.arbitrate) {
        chosen = table == 0 ? 0 : (chosen == 0 ? table : chosen);
    }
    d->class_id = chosen;
    d->mode = chosen ? PQLF_MODE_AVOID : PQLF_MODE_GOAL;
    PQLF_STAGE_MARK(3);
    execute(s, chosen, d->bearing, d);
}

/* --- the frames out (encode_command, Controller._send_status) -------------------------------------- */

#ifndef PQLF_CONTROLLER_NO_CAN
static void command_frame(const pqlf_state *s, const pqlf_decision *d, int64_t tick, pqlf_can_frame *out)
{
    struct pqlf_dbc_steering_cmd_t m;
    m.mode = d->mode;
    m.class_id = d->class_id;
    m.steering = (int16_t)d->steering_cdeg;
    m.speed = (int16_t)d->speed_mmps;
    m.alive_counter = pqlf_i_counter_byte(s, tick);
    m.checksum = 0;
    pqlf_dbc_steering_cmd_pack(out->data, &m, PQLF_CAN_MAX_DLC);
    finish_frame(s, out, PQLF_DBC_STEERING_CMD_FRAME_ID);
}
#endif /* PQLF_CONTROLLER_NO_CAN */

uint8_t pqlf_i_status_faults(pqlf_state *s, const pqlf_decision *d)
{
    uint8_t faults = d->mode == PQLF_MODE_STOP ? d->faults : 0;
    if (s->rejected_total > s->status_rejected) {
        faults |= PQLF_FAULT_FRAME;
    }
    if (s->long_loops > s->status_long_loops) {
        faults |= PQLF_FAULT_LONG_LOOP;
    }
    s->status_rejected = s->rejected_total;
    s->status_long_loops = s->long_loops;
    return faults;
}

uint16_t pqlf_i_saturate16(uint32_t v) { return (uint16_t)(v > 0xFFFFu ? 0xFFFFu : v); }

#ifndef PQLF_CONTROLLER_NO_CAN
static void status_frame(pqlf_state *s, const pqlf_decision *d, int64_t tick, pqlf_can_frame *out)
{
    struct pqlf_dbc_controller_status_t m;
    m.mode = d->mode;
    m.faults = pqlf_i_status_faults(s, d);
    m.rejected_frames = pqlf_i_saturate16(s->rejected_total);
    m.long_loops = pqlf_i_saturate16(s->long_loops);
    m.alive_counter = pqlf_i_counter_byte(s, tick);
    m.checksum = 0;
    pqlf_dbc_controller_status_pack(out->data, &m, PQLF_CAN_MAX_DLC);
    finish_frame(s, out, PQLF_DBC_CONTROLLER_STATUS_FRAME_ID);
}
#endif /* PQLF_CONTROLLER_NO_CAN */

/* --- shared by both protocols (pqlf_controller_internal.h) ------------------------------------------ */

void pqlf_i_begin(pqlf_state *s, pqlf_decision *d)
{
    memset(d, 0, sizeof *d);
    d->policy_class = -1;
    d->distance_mm = -1;
    s->rx_ticks += 1;
}

void pqlf_i_reject(pqlf_state *s, pqlf_reject reason)
{
    s->rejected[reason] += 1;
    s->rejected_total += 1;
}

void pqlf_i_decide(pqlf_state *s, int64_t tick, pqlf_decision *d)
{
    decide(s, tick, d);
    s->previous_cdeg = d->steering_cdeg;
}

/* Whether n (> 0) divides tick, without a 64-bit division: a tick below 2^32 (every tick in 13 years
 * at 10 Hz) in one 32-bit division, else bit by bit (the remainder stays below n < 2^31). */
static bool divides(int32_t n, int64_t tick)
{
    uint64_t v = tick < 0 ? 0u - (uint64_t)tick : (uint64_t)tick;
    uint32_t d = (uint32_t)n;
    uint32_t r = 0;
    int32_t bit;
    if (v >> 32 == 0u) {
        return (uint32_t)v % d == 0u;
    }
    for (bit = 63; bit >= 0; --bit) {
        r = (r << 1) | (uint32_t)((v >> bit) & 1u);
        r = r >= d ? r - d : r;
    }
    return r == 0u;
}

bool pqlf_i_status_due(const pqlf_state *s, int64_t tick)
{
    return s->config.status_every > 0 && divides(s->config.status_every, tick);
}

/* --- the public functions -------------------------------------------------------------------- */

bool pqlf_kernel_linked(void)
{
#ifdef PQLF_CONTROLLER_KERNEL
    return true;
#else
    return false;
#endif
}

const char *pqlf_kernel_model(void)
{
#ifdef PQLF_CONTROLLER_KERNEL
    return PQLF_MODEL_SHA256;
#else
    return "";
#endif
}

void pqlf_config_defaults(pqlf_config *c)
{
    memset(c, 0, sizeof *c);
    c->arrival_mm = PQLF_DEFAULT_ARRIVAL_MM;
    c->threshold_cm = PQLF_DEFAULT_THRESHOLD_CM;
    c->stale_ticks = PQLF_DEFAULT_STALE_TICKS;
    c->max_range_cm = PQLF_DEFAULT_MAX_RANGE_CM;
    c->sonar_floor_cm = PQLF_DEFAULT_SONAR_FLOOR_CM;
    c->workspace_mm[0] = -PQLF_DEFAULT_WORKSPACE_MM; /* north min */
    c->workspace_mm[1] = PQLF_DEFAULT_WORKSPACE_MM;  /* north max */
    c->workspace_mm[2] = -PQLF_DEFAULT_WORKSPACE_MM; /* east min */
    c->workspace_mm[3] = PQLF_DEFAULT_WORKSPACE_MM;  /* east max */
    c->jump_step_mm = PQLF_DEFAULT_JUMP_STEP_MM;
    c->jump_margin_mm = PQLF_DEFAULT_JUMP_MARGIN_MM;
    c->forward_mmps = PQLF_DEFAULT_FORWARD_MMPS;
    c->avoid_mmps = PQLF_DEFAULT_AVOID_MMPS;
    c->turn_mmps = PQLF_DEFAULT_TURN_MMPS;
    c->step_cdeg = PQLF_DEFAULT_STEP_CDEG;
    c->centring_cdeg_per_cm = PQLF_DEFAULT_CENTRING_CDEG_PER_CM;
    c->centring_range_cm = PQLF_DEFAULT_CENTRING_RANGE_CM;
    c->centring_max_cdeg = PQLF_DEFAULT_CENTRING_MAX_CDEG;
    c->status_every = PQLF_DEFAULT_STATUS_EVERY;
    c->require_position = true;
    c->require_heading = true;
    c->arbitrate = true;
}

/* A goal coordinate within the wire's +/-PQLF_POSITION_LIMIT_MM (the Python model refuses one beyond). */
static int32_t clamp_position(int32_t v, bool *clamped)
{
    int32_t limited = v > PQLF_POSITION_LIMIT_MM ? PQLF_POSITION_LIMIT_MM : v;
    limited = limited < -PQLF_POSITION_LIMIT_MM ? -PQLF_POSITION_LIMIT_MM : limited;
    *clamped = *clamped || limited != v;
    return limited;
}

void pqlf_init(pqlf_state *s, const pqlf_config *config)
{
    uint32_t i;
    memset(s, 0, sizeof *s);
    s->config = *config;
    (void)pqlf_set_goal(s, config->goal_mm[0], config->goal_mm[1]);
    for (i = 0; i < PQLF_N_RANGES; ++i) {
        s->range_tick[i] = NEVER;
    }
    s->position_tick = NEVER;
    s->heading_tick = NEVER;
    s->good_tick = NEVER;
}

bool pqlf_set_goal(pqlf_state *s, int32_t north_mm, int32_t east_mm)
{
    bool clamped = false;
    s->config.goal_mm[0] = clamp_position(north_mm, &clamped);
    s->config.goal_mm[1] = clamp_position(east_mm, &clamped);
    s->arrived = false;
    return !clamped;
}

/* Every received frame's freshness forgotten (plain counters and FVs do not mix). */
static void forget_counters(pqlf_state *s)
{
#ifndef PQLF_CONTROLLER_NO_CAN
    memset(s->alive, 0, sizeof s->alive);
#endif
#ifndef PQLF_CONTROLLER_NO_SERIAL
    memset(s->seq, 0, sizeof s->seq);
#endif
    (void)s;
}

void pqlf_set_key(pqlf_state *s, const uint8_t key[PQLF_AES128_KEY_BYTES])
{
    if (!s->keyed) {
        forget_counters(s);
    }
    pqlf_cmac_init(&s->mac, key);
    s->keyed = true;
}

void pqlf_clear_key(pqlf_state *s)
{
    pqlf_cmac_clear(&s->mac);
    if (s->keyed) {
        forget_counters(s);
    }
    s->keyed = false;
}

static void get_tracks(const pqlf_counter *tracks, uint32_t n, uint32_t *last, bool *accepted)
{
    uint32_t i;
    for (i = 0; i < n; ++i) {
        last[i] = tracks[i].present ? tracks[i].last : 0u;
        accepted[i] = tracks[i].present;
    }
}

/* A restored track: its last FV, due now (the receive clock), so the next newer FV is on time. */
static void set_tracks(pqlf_counter *tracks, uint32_t n, const uint32_t *last, const bool *accepted, int64_t now)
{
    uint32_t i;
    for (i = 0; i < n; ++i) {
        memset(&tracks[i], 0, sizeof tracks[i]);
        if (accepted[i]) {
            (void)counter_first(&tracks[i], last[i], now);
        }
    }
}

void pqlf_get_freshness(const pqlf_state *s, pqlf_freshness *out)
{
    memset(out, 0, sizeof *out);
    out->tx_next = s->tx_fv;
#ifndef PQLF_CONTROLLER_NO_CAN
    get_tracks(s->alive, PQLF_N_SENSOR_FRAMES, out->can_rx, out->can_rx_accepted);
#endif
#ifndef PQLF_CONTROLLER_NO_SERIAL
    get_tracks(s->seq, PQLF_N_SERIAL_STREAMS, out->serial_rx, out->serial_rx_accepted);
#endif
}

void pqlf_set_freshness(pqlf_state *s, const pqlf_freshness *in)
{
    s->tx_fv = in->tx_next;
#ifndef PQLF_CONTROLLER_NO_CAN
    set_tracks(s->alive, PQLF_N_SENSOR_FRAMES, in->can_rx, in->can_rx_accepted, s->rx_ticks);
#endif
#ifndef PQLF_CONTROLLER_NO_SERIAL
    set_tracks(s->seq, PQLF_N_SERIAL_STREAMS, in->serial_rx, in->serial_rx_accepted, s->rx_ticks);
#endif
}

#ifndef PQLF_CONTROLLER_NO_CAN
uint8_t pqlf_step(pqlf_state *s, const pqlf_can_frame *frames_in, uint32_t n, int64_t now_tick, pqlf_can_frame out[2],
                  pqlf_decision *decision)
{
    pqlf_decision local;
    pqlf_decision *d = decision ? decision : &local;
    uint32_t i;
    pqlf_i_begin(s, d);
    for (i = 0; i < n; ++i) {
        pqlf_reject reason = take_frame(s, &frames_in[i], now_tick);
        if (reason != PQLF_REJECT_NONE) {
            pqlf_i_reject(s, reason);
        } else {
            s->accepted += 1;
        }
    }
    pqlf_i_decide(s, now_tick, d);
    PQLF_STAGE_MARK(4);
    command_frame(s, d, now_tick, &out[0]);
    if (pqlf_i_status_due(s, now_tick)) {
        status_frame(s, d, now_tick, &out[1]);
        pqlf_i_advance_fv(s);
        return 2;
    }
    pqlf_i_advance_fv(s);
    return 1;
}
#endif /* PQLF_CONTROLLER_NO_CAN */
