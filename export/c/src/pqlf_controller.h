/*
 * pqlf_controller.h - the whole 100 ms controller step in C99, integer only, no heap, no globals.
 *
 * pqlf_step() does exactly what one Controller.tick (controller/loop.py) does over CAN: the frame
 * checks of controller/pqlf.dbc (DLC, CRC-8/SAE-J1850, the alive counter's freshness rule of
 * CounterCheck in controller/codecs/common.py, the heading's limits), the sensor state and its
 * staleness, the failsafe (STOP), the integer goal geometry and arrival (controller/goal.py), the
 * policy (the steering table, or with PQLF_CONTROLLER_KERNEL the fixed-point kernel of pqlf_infer.c:
 * the perceptron of the three ranges, or the PQLF Q-network of the ranges and the goal geometry),
 * the arbitration, the executor (controller/execute.py) and the STEERING_CMD and CONTROLLER_STATUS
 * frames. Byte-identical to the Python model (tests/firmware). All state lives in pqlf_state.
 *
 * Files: this header, pqlf_controller.c, the generated pqlf_controller_config.h and cantools'
 * pqlf_dbc.h/.c (export/controller_codegen.py); for the kernel also pqlf_infer.* and pqlf_model.h.
 */
#ifndef PQLF_CONTROLLER_H
#define PQLF_CONTROLLER_H

#include <stdint.h>

#include "pqlf_controller_config.h"

#ifdef __cplusplus
extern "C" {
#endif

#define PQLF_FRAME_EXTENDED 0x01u /* 29-bit id */
#define PQLF_FRAME_REMOTE 0x02u
#define PQLF_FRAME_ERROR 0x04u


/* One classic CAN frame, in or out. dlc is the payload length (data beyond 8 bytes is never read). */
typedef struct {
    uint32_t id;
    uint8_t flags;
    uint8_t dlc;
    uint8_t data[8];
} pqlf_can_frame;

/* Why a frame was rejected: the Python link's rejection reasons, in this order. */
enum pqlf_reject {
    PQLF_REJECT_ERROR_FRAME,
    PQLF_REJECT_REMOTE,
    PQLF_REJECT_UNKNOWN_ID,
    PQLF_REJECT_DLC,
    PQLF_REJECT_CHECKSUM,
    PQLF_REJECT_UNEXPECTED_TYPE,
    PQLF_REJECT_RANGE,
    PQLF_REJECT_ALIVE_REPEAT,
    PQLF_REJECT_ALIVE_BACKWARDS,
    PQLF_REJECT_ALIVE_LATE,
    PQLF_REJECT_GARBAGE,       /* serial: bytes outside any frame (one per run) */
    PQLF_REJECT_TRUNCATED,
    PQLF_REJECT_LENGTH,
    PQLF_REJECT_UNKNOWN_TYPE,
    PQLF_REJECT_FIELD,
    PQLF_REJECT_SEQ_REPEAT,
    PQLF_REJECT_SEQ_BACKWARDS,
    PQLF_REJECT_SEQ_LATE,
    PQLF_REJECT_COUNT
};

/* The controller's tuning in integer units (see pqlf_config_defaults and ControllerConfig). */
typedef struct {
    int32_t goal_mm[2];      /* north, east */
    int32_t arrival_mm;      /* arrived when E < this */
    int32_t threshold_cm;    /* a sonar below this is blocked */
    int32_t stale_ticks;     /* a reading this many ticks old is stale */
    int32_t min_range_cm;
    int32_t max_range_cm;
    int32_t workspace_mm[4]; /* north min, north max, east min, east max */
    int32_t jump_step_mm;    /* farthest plausible move per tick */
    int32_t jump_margin_mm;
    int32_t forward_mmps;
    int32_t avoid_mmps;
    int32_t turn_mmps;
    int32_t step_cdeg;       /* goal-seeking steering change per tick; -1: unlimited */
    int32_t centring_cdeg_per_cm; /* corridor class: cdeg toward the wider side per cm of (R - L) */
    int32_t centring_range_cm;    /* corridor class: a range counts for centring up to this */
    int32_t centring_max_cdeg;    /* corridor class: centring limit either way */
    int32_t status_every;    /* a CONTROLLER_STATUS every this many ticks; 0: never */
    uint8_t require_position;
    uint8_t require_heading;
    uint8_t arbitrate;
    uint8_t use_kernel;      /* 1: the fixed-point kernel decides (needs PQLF_CONTROLLER_KERNEL) */
} pqlf_config;

/* One alive counter's receiver state (CounterCheck's _Track). */
typedef struct {
    int64_t due;
    int64_t base_at;
    int32_t last;
    int32_t base;
    int32_t run;
    uint8_t base_backwards;
    uint8_t present;
} pqlf_counter;

typedef struct {
    pqlf_config config;
    pqlf_counter alive[3];   /* SONAR_RANGES, POSITION, HEADING */
    int64_t rx_ticks;        /* steps so far: the clock that dates frames */
    int64_t range_tick[3];
    int64_t position_tick;
    int64_t good_tick;
    int64_t heading_tick;
    int32_t position_mm[2];
    int32_t good_mm[2];
    int32_t heading;         /* 1e-4 rad, wrapped */
    int32_t previous_cdeg;
    uint32_t rejected[PQLF_REJECT_COUNT];
    uint32_t rejected_total;
    uint32_t status_rejected;
    uint32_t long_loops;     /* set by the caller's loop, reported in the status frame */
    uint32_t status_long_loops;
    uint32_t stop_ticks;
    uint16_t range_cm[3];
    uint8_t range_ok[3];
    uint8_t position_known;  /* a fix within the wire's range was received */
    uint8_t position_ok;
    uint8_t has_good;
    uint8_t heading_ok;
    uint8_t arrived;
    pqlf_counter seq[2];     /* serial SONAR, POSE sequence numbers */
    uint8_t held[PQLF_SERIAL_MAX_FRAME]; /* serial: the start of a frame not complete yet */
    uint8_t n_held;
} pqlf_state;

/* What the step decided (for the caller's trace; the frames carry the same). */
typedef struct {
    int32_t steering_cdeg;
    int32_t speed_mmps;
    int32_t distance_mm;     /* -1: unknown */
    int32_t bearing;         /* 1e-4 rad; 0 when unknown */
    uint8_t mode;
    uint8_t class_id;
    int8_t policy_class;     /* -1: the policy was not asked */
    uint8_t faults;
} pqlf_decision;

/* 1 when the fixed-point kernel is linked in (built with PQLF_CONTROLLER_KERNEL), else 0. */
uint8_t pqlf_kernel_linked(void);

/* The sha256 of the model.json the linked kernel was exported from ("" without a kernel). */
const char *pqlf_kernel_model(void);

/* The shipped defaults (ControllerConfig), goal (0, 0). */
void pqlf_config_defaults(pqlf_config *config);

/* A fresh controller (stopped, nothing heard). */
void pqlf_init(pqlf_state *state, const pqlf_config *config);

/* A new goal; clears the arrival latch. */
void pqlf_set_goal(pqlf_state *state, int32_t north_mm, int32_t east_mm);

/* One tick: frames_in[0..n-1] as received since the last tick, the tick index now_tick; writes
 * the STEERING_CMD into out[0] and, when due, the CONTROLLER_STATUS into out[1]; returns how many
 * frames it wrote (1 or 2). decision may be NULL. Never fails: bad frames are counted. */
uint8_t pqlf_step(pqlf_state *state, const pqlf_can_frame *frames_in, uint32_t n, int64_t now_tick,
                  pqlf_can_frame out[2], pqlf_decision *decision);

/* The same tick over the binary serial protocol (controller/codecs/serial_codec.py): bytes_in[0..n-1]
 * as read since the last tick (any split, any garbage; n = 0 is a silent period), deframed with
 * resynchronisation; writes the COMMAND frame and, when due, the STATUS frame into out[0..cap-1]
 * (PQLF_SERIAL_OUT_BYTES is always enough) and returns the bytes written (0 when cap is too small).
 * Use one pqlf_state for one protocol. */
uint32_t pqlf_step_serial(pqlf_state *state, const uint8_t *bytes_in, uint32_t n, int64_t now_tick, uint8_t *out,
                          uint32_t cap, pqlf_decision *decision);

#ifdef __cplusplus
}
#endif

#endif /* PQLF_CONTROLLER_H */
