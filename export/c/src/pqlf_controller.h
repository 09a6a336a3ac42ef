/* SPDX-License-Identifier: MIT */
/**
 * @file pqlf_controller.h
 * @brief The whole 100 ms controller step in C99: integer only, no heap, no globals.
 *
 * pqlf_step() does exactly what one Controller.tick (controller/loop.py) does over CAN, and
 * pqlf_step_serial() the same over the binary serial protocol: the frame checks of
 * controller/pqlf.dbc (DLC, CRC-8/SAE-J1850, the alive counter's freshness rule of CounterCheck in
 * controller/codecs/common.py, the heading's limits), the sensor state and its staleness, the
 * failsafe (STOP), the integer goal geometry and arrival (controller/goal.py), the policy (the
 * steering table or, built with PQLF_CONTROLLER_KERNEL, the fixed-point kernel of pqlf_infer.c: the
 * perceptron of the three ranges or the PQLF Q-network of the ranges and the goal geometry), the
 * arbitration, the executor (controller/execute.py) and the frames out. Byte-identical to the Python
 * model (tests/firmware).
 *
 * Memory: every byte of state is in the caller's pqlf_state (static or on the caller's stack, never
 * allocated here); a step uses a bounded stack of its own. One pqlf_state per controller and per
 * protocol; the functions are reentrant for distinct states.
 *
 * Secured links (docs/SECURITY.md, "The secured frames"): after pqlf_set_key() the step takes only
 * AUTOSAR-SecOC-style authenticated frames (CAN FD frames of 16 bytes with ids plain + 0x400; serial
 * TYPE | 0x40) whose AES-128-CMAC verifies and whose 32-bit freshness value (FV) is newer than the
 * last one accepted for its frame, and sends only such frames, each carrying the step's FV. Without a
 * key it runs the plain frames exactly as before.
 *
 * Keeping the FV across a reboot (pqlf_get_freshness / pqlf_set_freshness; the application's
 * non-volatile memory, written atomically):
 *   - tx: before the first step, store tx_next + PQLF_FRESHNESS_TX_RESERVE and restore that value at
 *     the next boot; store again whenever tx_next comes within reach of the stored value, so no FV is
 *     ever sent twice whatever the way the controller stops;
 *   - rx: store the accepted values every PQLF_FRESHNESS_RX_EVERY steps and at a clean stop; after an
 *     unclean stop restore each accepted value + PQLF_FRESHNESS_RX_EVERY (a frame accepted after the
 *     last store is never accepted again; at most that many steps of STOP while the sender catches up);
 *   - call pqlf_set_freshness() after pqlf_init() and pqlf_set_key(), before the first step.
 *
 * Build flags: PQLF_CONTROLLER_NO_SERIAL leaves the serial receive state out of pqlf_state (a CAN
 * image; pqlf_controller_serial.c is then not compiled), PQLF_CONTROLLER_NO_CAN the CAN alive counters
 * (a serial image; pqlf_step is then not defined). Without either, both protocols are there.
 *
 * Files: this header, pqlf_controller.c, pqlf_controller_serial.c, pqlf_controller_internal.h, the
 * generated pqlf_controller_config.h and cantools' pqlf_dbc.h/.c (export/controller_codegen.py), and
 * the AES-CMAC pqlf_cmac.c/.h; for the kernel also pqlf_infer.c/.h and the exported pqlf_model.h.
 *
 * Units: distances in mm (positions, goal) or cm (sonar ranges), speeds in mm/s, steering in
 * centidegrees (cdeg, clockwise positive), headings and bearings in 1e-4 rad, time in ticks (one
 * call of a step function; the caller's period, 100 ms as shipped).
 */
#ifndef PQLF_CONTROLLER_H
#define PQLF_CONTROLLER_H

#include <stdbool.h>
#include <stdint.h>

#include "pqlf_cmac.h"
#include "pqlf_controller_config.h"

#if defined(PQLF_CONTROLLER_NO_SERIAL) && defined(PQLF_CONTROLLER_NO_CAN)
#error "PQLF_CONTROLLER_NO_SERIAL and PQLF_CONTROLLER_NO_CAN leave no protocol"
#endif

#ifdef __cplusplus
extern "C" {
#endif

/** @name pqlf_can_frame.flags bits */
/**@{*/
#define PQLF_FRAME_EXTENDED 0x01u /**< a 29-bit identifier (the controller's frames are all 11-bit) */
#define PQLF_FRAME_REMOTE 0x02u   /**< a remote (RTR) frame */
#define PQLF_FRAME_ERROR 0x04u    /**< an error frame reported by the CAN controller */
#define PQLF_FRAME_FD 0x08u /**< a CAN FD frame (set on the secured frames the step sends; not checked on input) */
/**@}*/

#define PQLF_CAN_MAX_DLC 8u      /**< bytes of a classic CAN frame's payload (every plain frame's) */
#define PQLF_CAN_FD_BYTES 16u    /**< bytes of a secured CAN FD frame's payload */
#define PQLF_N_RANGES 3u         /**< sonars: left, front, right (in this order everywhere) */
#define PQLF_N_SENSOR_FRAMES 3u  /**< CAN sensor frames with an alive counter: SONAR_RANGES, POSITION, HEADING */
#define PQLF_N_SERIAL_STREAMS 2u /**< serial sensor frames with a sequence number: SONAR, POSE */

/** One CAN frame (classic, or CAN FD up to 16 bytes), received or to send. */
typedef struct {
    uint32_t id;   /**< the identifier (11 bits unless PQLF_FRAME_EXTENDED) */
    uint8_t flags; /**< PQLF_FRAME_* bits; 0 for a plain data frame */
    uint8_t dlc;   /**< payload length in bytes (8 plain, 16 secured); bytes beyond it are never read */
    uint8_t data[PQLF_CAN_FD_BYTES]; /**< the payload; the step never writes beyond dlc */
} pqlf_can_frame;

/**
 * Why a frame (or serial bytes) was rejected: the Python link's rejection reasons, in this order,
 * and the index into pqlf_state.rejected.
 */
typedef enum pqlf_reject {
    PQLF_REJECT_NONE = -1,       /**< not a rejection: the frame was taken (never counted) */
    PQLF_REJECT_ERROR_FRAME,     /**< CAN: an error frame */
    PQLF_REJECT_REMOTE,          /**< CAN: a remote frame */
    PQLF_REJECT_UNKNOWN_ID,      /**< CAN: an identifier the DBC does not define, or an extended one */
    PQLF_REJECT_DLC,             /**< CAN: a payload that is not 8 bytes */
    PQLF_REJECT_CHECKSUM,        /**< the CRC does not match */
    PQLF_REJECT_UNEXPECTED_TYPE, /**< a frame the controller sends itself (command, status) */
    PQLF_REJECT_RANGE,           /**< a heading beyond its limits */
    PQLF_REJECT_ALIVE_REPEAT,    /**< CAN: the alive counter did not advance */
    PQLF_REJECT_ALIVE_BACKWARDS, /**< CAN: the alive counter went back */
    PQLF_REJECT_ALIVE_LATE,      /**< CAN: the alive counter is behind the frame's time */
    PQLF_REJECT_GARBAGE,         /**< serial: bytes outside any frame (one per run) */
    PQLF_REJECT_TRUNCATED,       /**< serial: a frame cut short by the next one or by silence */
    PQLF_REJECT_LENGTH,          /**< serial: a length byte beyond the largest payload or not the type's */
    PQLF_REJECT_UNKNOWN_TYPE,    /**< serial: a type byte the protocol does not define */
    PQLF_REJECT_FIELD,           /**< serial: a POSE frame's flags are empty or unknown */
    PQLF_REJECT_SEQ_REPEAT,      /**< serial: the sequence number did not advance */
    PQLF_REJECT_SEQ_BACKWARDS,   /**< serial: the sequence number went back */
    PQLF_REJECT_SEQ_LATE,        /**< serial: the sequence number is behind the frame's time */
    PQLF_REJECT_UNAUTHENTICATED, /**< secured link: a plain frame (Python "unauthenticated") */
    PQLF_REJECT_MAC,             /**< secured link: the MAC does not verify (Python "mac"); nothing of it is used */
    PQLF_REJECT_COUNT            /**< the number of reasons (not a reason) */
} pqlf_reject;

/**
 * The controller's tuning in integer units (ControllerConfig of controller/loop.py, converted as
 * controller/firmware.py integer_config converts it). Fill it with pqlf_config_defaults(), change
 * what differs, then pass it to pqlf_init(), which copies it.
 */
typedef struct {
    int32_t goal_mm[2];           /**< the goal: north, east in mm */
    int32_t arrival_mm;           /**< arrived (and stopped for good) when the goal is nearer than this, mm */
    int32_t threshold_cm;         /**< a sonar range below this is blocked, cm */
    int32_t stale_ticks;          /**< a reading this many ticks old (or older) is stale */
    int32_t min_range_cm;         /**< a sonar range below this is implausible, cm */
    int32_t max_range_cm;         /**< a sonar range above this is implausible, cm */
    int32_t sonar_floor_cm;       /**< a plausible range at or below this is used as 0 cm, blocked; 0: ideal */
    int32_t workspace_mm[4];      /**< plausible positions: north min, north max, east min, east max in mm */
    int32_t jump_step_mm;         /**< farthest plausible move per tick, mm */
    int32_t jump_margin_mm;       /**< added to the plausible move of any span, mm */
    int32_t forward_mmps;         /**< speed while steering to the goal, mm/s */
    int32_t avoid_mmps;           /**< speed of the corridor class (no fixed turn), mm/s */
    int32_t turn_mmps;            /**< speed while turning away from an obstacle, mm/s */
    int32_t step_cdeg;            /**< goal-seeking steering change per tick, cdeg; -1: unlimited */
    int32_t centring_cdeg_per_cm; /**< corridor class: cdeg toward the wider side per cm of (right - left) */
    int32_t centring_range_cm;    /**< corridor class: a range counts for centring up to this, cm */
    int32_t centring_max_cdeg;    /**< corridor class: centring limit either way, cdeg */
    int32_t status_every;         /**< a status frame every this many ticks (tick % status_every == 0); 0: never */
    bool require_position;        /**< stop without a usable position fix */
    bool require_heading;         /**< stop without a usable heading */
    bool arbitrate;               /**< arbitrate the policy's class against the table (false: as the policy says) */
    bool use_kernel;              /**< the fixed-point kernel decides (needs PQLF_CONTROLLER_KERNEL), else the table */
} pqlf_config;

/** One alive counter's (or sequence number's, or secured FV's) receiver state: CounterCheck's _Track. Internal. */
typedef struct {
    int64_t due;         /**< the tick the last accepted value was due */
    int64_t base_at;     /**< the tick the run of confirming values started */
    uint32_t last;       /**< the last accepted value (a secured link's: the whole 32-bit FV) */
    int32_t base;        /**< the last value of the confirming run */
    int32_t run;         /**< values in the confirming run; 0: none */
    bool base_backwards; /**< the run began with a backwards step */
    bool present;        /**< a value was ever received */
} pqlf_counter;

/**
 * Everything the controller remembers between ticks. Caller-owned: declare one (static or on a
 * stack that outlives the controller), set it up with pqlf_init(), then pass it to every step. The
 * fields are the step's; a caller reads the counters and writes long_loops only.
 */
typedef struct {
    pqlf_config config; /**< the tuning, copied by pqlf_init() */
#ifndef PQLF_CONTROLLER_NO_CAN
    pqlf_counter alive[PQLF_N_SENSOR_FRAMES]; /**< CAN alive counters (or FVs): SONAR_RANGES, POSITION, HEADING */
#endif
    int64_t rx_ticks;                     /**< steps so far: the clock that dates frames */
    int64_t range_tick[PQLF_N_RANGES];    /**< the tick each range was received */
    int64_t position_tick;                /**< the tick the position fix was received */
    int64_t good_tick;                    /**< the tick of the last plausible position fix */
    int64_t heading_tick;                 /**< the tick the heading was received */
    int32_t position_mm[2];               /**< the last position fix: north, east in mm */
    int32_t good_mm[2];                   /**< the last plausible position fix: north, east in mm */
    int32_t heading;                      /**< the last heading, 1e-4 rad in (-pi, pi] */
    int32_t previous_cdeg;                /**< the steering sent last tick, cdeg */
    uint32_t rejected[PQLF_REJECT_COUNT]; /**< rejections so far, by pqlf_reject */
    uint32_t rejected_total;              /**< rejections so far, all reasons */
    uint32_t status_rejected;             /**< rejected_total at the last status frame */
    uint32_t long_loops;                  /**< long loops so far: set by the caller, reported in the status */
    uint32_t status_long_loops;           /**< long_loops at the last status frame */
    uint32_t stop_ticks;                  /**< ticks decided in STOP for a fault */
    uint32_t accepted;                    /**< frames taken so far: every check passed, the reading used */
    uint16_t range_cm[PQLF_N_RANGES];     /**< the last ranges, cm (0xFFFF: no measurement) */
    bool range_ok[PQLF_N_RANGES];         /**< each last range was plausible */
    bool position_known;                  /**< a fix within the wire's range was received */
    bool position_ok;                     /**< the last fix was plausible (workspace and jump) */
    bool has_good;                        /**< a plausible fix was ever received */
    bool heading_ok;                      /**< a heading was received */
    bool arrived;                         /**< the goal was reached (cleared by pqlf_set_goal) */
    bool keyed;                           /**< a key is set: secured frames only (pqlf_set_key) */
#ifndef PQLF_CONTROLLER_NO_SERIAL
    pqlf_counter seq[PQLF_N_SERIAL_STREAMS]; /**< serial sequence numbers (or FVs): SONAR, POSE */
    uint8_t held[PQLF_SERIAL_SEC_MAX_FRAME]; /**< serial: the start of a frame not complete yet */
    uint8_t n_held;                          /**< serial: bytes in held */
#endif
    uint32_t tx_fv;    /**< secured: the FV of the next step's frames (the controller's cycle counter) */
    pqlf_cmac_ctx mac; /**< secured: the expanded key (pqlf_set_key); all zero without one */
} pqlf_state;

/**
 * The freshness values to keep across a reboot (pqlf_get_freshness / pqlf_set_freshness): the next FV
 * the controller sends and, per received frame, the last FV accepted. Meaningful on a secured link.
 */
typedef struct {
    uint32_t tx_next;                      /**< the FV of the next step's frames */
    uint32_t can_rx[PQLF_N_SENSOR_FRAMES]; /**< CAN: last FV accepted of SONAR_RANGES_SEC, POSITION_SEC, HEADING_SEC */
    bool can_rx_accepted
        [PQLF_N_SENSOR_FRAMES]; /**< CAN: whether one was accepted (else the next is taken as it comes) */
    uint32_t serial_rx[PQLF_N_SERIAL_STREAMS];      /**< serial: last FV accepted of SONAR_SEC, POSE_SEC */
    bool serial_rx_accepted[PQLF_N_SERIAL_STREAMS]; /**< serial: whether one was accepted */
} pqlf_freshness;

#define PQLF_FRESHNESS_TX_RESERVE 1024u /**< the recipe's tx reservation: FVs stored ahead of the next one sent */
#define PQLF_FRESHNESS_RX_EVERY 10u     /**< the recipe's rx interval: steps between stores of the accepted FVs */

/** What one step decided, for the caller's trace (the frames out carry the same). */
typedef struct {
    int32_t steering_cdeg; /**< steering, cdeg clockwise positive */
    int32_t speed_mmps;    /**< speed, mm/s */
    int32_t distance_mm;   /**< distance to the goal, mm; -1: unknown */
    int32_t bearing;       /**< the goal's bearing relative to the heading, 1e-4 rad; 0 when unknown */
    uint8_t mode;          /**< a pqlf_mode */
    uint8_t class_id;      /**< the class executed (0: steer to the goal) */
    int8_t policy_class;   /**< the class the policy chose before arbitration; -1: the policy was not asked */
    uint8_t faults;        /**< pqlf_fault bits of every reason to stop; 0 unless mode is PQLF_MODE_STOP */
} pqlf_decision;

/**
 * @brief Whether the fixed-point kernel is linked in.
 * @return true when built with PQLF_CONTROLLER_KERNEL (pqlf_config.use_kernel can take effect).
 */
bool pqlf_kernel_linked(void);

/**
 * @brief The model the linked kernel was exported from.
 * @return the sha256 (hex) of its model.json, a static string; "" without a kernel.
 */
const char *pqlf_kernel_model(void);

/**
 * @brief The shipped defaults (ControllerConfig's), with the goal at (0, 0) and use_kernel false.
 * @param config written in full; caller-owned.
 */
void pqlf_config_defaults(pqlf_config *config);

/**
 * @brief A fresh controller: stopped, nothing heard, no rejections.
 * @param state written in full; caller-owned, it must outlive every step on it.
 * @param config copied into state; the caller may reuse it.
 */
void pqlf_init(pqlf_state *state, const pqlf_config *config);

/**
 * @brief A new goal; clears the arrival latch, so the controller moves again.
 *
 * A coordinate beyond +/-PQLF_POSITION_LIMIT_MM (the wire's int24 mm, where the Python model refuses
 * a goal) is clamped to the limit, so the geometry stays exact (pqlf_init() clamps config.goal_mm alike).
 * @param state an initialised controller.
 * @param north_mm the goal's north coordinate, mm.
 * @param east_mm the goal's east coordinate, mm.
 * @return true when the goal was taken as given, false when a coordinate was clamped.
 */
bool pqlf_set_goal(pqlf_state *state, int32_t north_mm, int32_t east_mm);

/**
 * @brief Secures the links: from the next step on only authenticated frames are taken and sent.
 *
 * The key is expanded into state->mac (round keys and subkeys): feed it at run time from the
 * device's key store; never compile it into a header. Going from plain to secured forgets the plain
 * counters (every received frame's freshness starts afresh: restore it with pqlf_set_freshness());
 * replacing one key by another keeps the FVs. The step's tx FV is not changed.
 * @param state an initialised controller.
 * @param key the 16 key bytes, read only (the caller may wipe them afterwards).
 */
void pqlf_set_key(pqlf_state *state, const uint8_t key[PQLF_AES128_KEY_BYTES]);

/**
 * @brief Back to the plain links: wipes the expanded key and forgets the received FVs.
 * @param state an initialised controller.
 */
void pqlf_clear_key(pqlf_state *state);

/**
 * @brief The freshness values to store (the recipe in this file's header).
 * @param state an initialised controller, read only.
 * @param out written in full; the entries of a protocol the build leaves out are 0 / false.
 */
void pqlf_get_freshness(const pqlf_state *state, pqlf_freshness *out);

/**
 * @brief Restores stored freshness values: the next FV sent, and per received frame the last FV
 *        accepted (a frame not newer than it is rejected, with no resync, ever).
 * @param state an initialised controller; call after pqlf_set_key(), before the first step.
 * @param in the values, read only (entries of a protocol the build leaves out are ignored).
 */
void pqlf_set_freshness(pqlf_state *state, const pqlf_freshness *in);

/**
 * @brief One tick over CAN. Never fails: a bad frame is counted in state->rejected and ignored.
 * @param state an initialised controller; updated.
 * @param frames_in the frames received since the last tick, in order of arrival (read only; may be
 *        NULL when n is 0).
 * @param n the number of frames in frames_in.
 * @param now_tick the tick index now (0, 1, 2, ... one per call; it dates the readings and sets the
 *        alive counter of the frames out).
 * @param out written: out[0] is the STEERING_CMD frame and, when a status is due, out[1] the
 *        CONTROLLER_STATUS frame (with a key: STEERING_CMD_SEC and CONTROLLER_STATUS_SEC, DLC 16).
 * @param decision written when not NULL: what the tick decided.
 * @return the number of frames written into out: 1 or 2.
 */
#ifndef PQLF_CONTROLLER_NO_CAN
uint8_t pqlf_step(pqlf_state *state, const pqlf_can_frame *frames_in, uint32_t n, int64_t now_tick,
                  pqlf_can_frame out[2], pqlf_decision *decision);
#endif

/**
 * @brief One tick over the binary serial protocol (controller/codecs/serial_codec.py).
 *
 * The bytes are deframed with resynchronisation, so any split of the stream across ticks and any
 * garbage give what the Python link gives; a tick with no bytes is a silent period. Use one
 * pqlf_state for one protocol.
 * @param state an initialised controller; updated (it holds a partial frame until the next tick).
 * @param bytes_in the bytes read since the last tick (read only; may be NULL when n is 0).
 * @param n the number of bytes in bytes_in.
 * @param now_tick the tick index now, as for pqlf_step().
 * @param out written: the COMMAND frame and, when a status is due, the STATUS frame after it (with a
 *        key: COMMAND_SEC and STATUS_SEC).
 * @param cap the bytes out can take; PQLF_SERIAL_OUT_BYTES is always enough without a key,
 *        PQLF_SERIAL_SEC_OUT_BYTES with one.
 * @param decision written when not NULL: what the tick decided.
 * @return the bytes written into out; 0 when cap cannot take the COMMAND frame (the tick is still
 *         decided and counted).
 */
#ifndef PQLF_CONTROLLER_NO_SERIAL
uint32_t pqlf_step_serial(pqlf_state *state, const uint8_t *bytes_in, uint32_t n, int64_t now_tick, uint8_t *out,
                          uint32_t cap, pqlf_decision *decision);
#endif

#ifdef __cplusplus
}
#endif

#endif /* PQLF_CONTROLLER_H */
