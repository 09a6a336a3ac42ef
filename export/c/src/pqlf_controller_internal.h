/* SPDX-License-Identifier: MIT */
/*
 * pqlf_controller_internal.h - what pqlf_controller.c shares with pqlf_controller_serial.c (not API).
 */
#ifndef PQLF_CONTROLLER_INTERNAL_H
#define PQLF_CONTROLLER_INTERNAL_H

#include <stdbool.h>
#include <stdint.h>

#include "pqlf_controller.h"

/* CounterCheck.check: PQLF_REJECT_NONE when accepted, else PQLF_REJECT_ALIVE_* (the serial caller maps
 * them to PQLF_REJECT_SEQ_*). */
pqlf_reject pqlf_i_counter_check(pqlf_counter *t, int32_t value, int64_t now);
/* A secured frame's freshness: the same rule on the whole 32-bit FV (modulus 2^32), never resynchronised. */
pqlf_reject pqlf_i_fv_check(pqlf_counter *t, uint32_t fv, int64_t now);
/* The FV's upper 24 bits from 3 bytes (uint24 LE) after its low byte, and their encoding. */
uint32_t pqlf_i_fv_of(uint8_t low, const uint8_t high[PQLF_SECOC_FV_HIGH_BYTES]);
void pqlf_i_put_fv_high(uint8_t high[PQLF_SECOC_FV_HIGH_BYTES], uint32_t fv);
/* The counter byte the step's frames carry: the FV's low byte with a key, else the tick's. */
uint8_t pqlf_i_counter_byte(const pqlf_state *s, int64_t tick);
/* After a step's frames are out: the next step's FV (with a key). */
void pqlf_i_advance_fv(pqlf_state *s);
/* SensorState._take_range x3, _take_position (whole mm), _take_heading (1e-4 rad, in the wire's range). */
void pqlf_i_take_ranges(pqlf_state *s, const uint16_t values[PQLF_N_RANGES], int64_t tick);
void pqlf_i_take_position(pqlf_state *s, int32_t north, int32_t east, int64_t tick);
void pqlf_i_take_heading(pqlf_state *s, int32_t raw, int64_t tick);
/* A tick: begin (decision cleared, the receive clock advanced), reject (counted), decide (and remember
 * the steering), whether a status is due, the status's fault bits (and its counters' new baseline). */
void pqlf_i_begin(pqlf_state *s, pqlf_decision *d);
void pqlf_i_reject(pqlf_state *s, pqlf_reject reason);
void pqlf_i_decide(pqlf_state *s, int64_t tick, pqlf_decision *d);
bool pqlf_i_status_due(const pqlf_state *s, int64_t tick);
uint8_t pqlf_i_status_faults(pqlf_state *s, const pqlf_decision *d);
uint16_t pqlf_i_saturate16(uint32_t v);
/* The Q-network's goal inputs from the integer geometry (1e-4 rad, mm): mrad and cm rounded half away
 * from zero (controller/policies.py EXACT_GETTERS); (0, 0) when the geometry is unknown. */
void pqlf_i_goal_inputs(bool known, int32_t bearing, int32_t distance, int32_t *bearing_mrad, int32_t *distance_cm);

#endif /* PQLF_CONTROLLER_INTERNAL_H */
