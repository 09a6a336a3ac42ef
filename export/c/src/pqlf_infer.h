/* SPDX-License-Identifier: MIT */
/**
 * @file pqlf_infer.h
 * @brief Integer-only inference for a pqlf dense ReLU network (C99, no heap, no float, no C library).
 *
 * Drop pqlf_infer.h, pqlf_infer.c and the generated pqlf_model.h into a firmware project and
 * compile pqlf_infer.c with it. Every number format, the rounding mode and the [out][in] weight
 * layout are documented at the top of pqlf_model.h.
 *
 * Arithmetic (identical to the Python reference controller/fixed_point.py):
 *   x[i]   = clamp(inputs[i], low[i], high[i])                 integers in the model's units
 *   acc[o] = bias[o] + sum_i weight[o][i] * x[i]                int32, no overflow (proven)
 *   hidden: y[o] = clamp(floor((acc[o]*mult[o] + 2^(shift[o]-1)) / 2^shift[o]), 0, 32767)   int16, per unit
 *   output: the raw int32 accumulators of the last layer.
 *
 * Memory: the model is const tables in flash; every function is reentrant and keeps its working
 * memory on the caller's stack (PQLF_STACK_BUFFER_BYTES of buffers); the caller owns every array
 * passed in or out.
 */
#ifndef PQLF_INFER_H
#define PQLF_INFER_H

#include <stdint.h>

#include "pqlf_model.h"

#ifdef __cplusplus
extern "C" {
#endif

/**
 * @brief The network's raw outputs for one input vector.
 * @param inputs PQLF_N_INPUTS integers in the model's input units (pqlf_model.h lists them; any
 *        int32: each is clamped to its trained range first). Read only.
 * @param outputs written: PQLF_N_OUTPUTS raw output-layer integers (real value = output times the
 *        scale in pqlf_model.h; comparing them needs no scale).
 */
void pqlf_infer(const int32_t *inputs, int32_t *outputs);

/**
 * @brief The index of the largest value; the lowest index wins a tie.
 * @param values n integers, read only.
 * @param n how many; must be at least 1.
 * @return the index, 0..n-1.
 */
uint16_t pqlf_argmax(const int32_t *values, uint16_t n);

/**
 * @brief pqlf_argmax() of pqlf_infer(): the class id (or greedy action) for one input vector.
 * @param inputs as for pqlf_infer().
 * @return the index of the largest output, 0..PQLF_N_OUTPUTS-1.
 */
uint16_t pqlf_predict(const int32_t *inputs);

#if PQLF_N_INPUTS == 3
/**
 * @brief The perceptron's entry point: the class of three sonar ranges.
 * @param left_cm the left range in whole cm as the sonar sends it (0..65535; clamped inside).
 * @param front_cm the front range, likewise.
 * @param right_cm the right range, likewise.
 * @return the class id (enum pqlf_class when the model has the class table).
 */
uint8_t pqlf_classify_cm(uint16_t left_cm, uint16_t front_cm, uint16_t right_cm);
#endif

#if PQLF_HAS_GOAL_INPUTS
/**
 * @brief The PQLF Q-network's entry point: the greedy action (a class id) of the ranges and the goal.
 *
 * Every input is clamped to its trained range. Convert the goal as the controller does:
 * lround(rad * 1000) and lround(m * 100) (C99 lround: ties away from zero), saturated to int32.
 * @param left_cm the left range in whole cm as the sonar sends it.
 * @param front_cm the front range in whole cm.
 * @param right_cm the right range in whole cm.
 * @param goal_bearing_mrad the goal's bearing relative to the heading, mrad, clockwise positive.
 * @param goal_distance_cm the goal's distance, whole cm.
 * @return the class id.
 */
uint8_t pqlf_classify_goal(uint16_t left_cm, uint16_t front_cm, uint16_t right_cm, int32_t goal_bearing_mrad,
                           int32_t goal_distance_cm);
#endif

#if PQLF_HAS_CLASS_TABLE
/**
 * @brief The name of a class.
 * @param class_id a class id.
 * @return a static string ("CLEAR", "FRONT", ...), or "?" for an unknown id.
 */
const char *pqlf_class_name(uint8_t class_id);

/**
 * @brief A class's steering angle.
 * @param class_id a class id.
 * @return degrees, clockwise positive; PQLF_STEER_TO_GOAL for class 0 (goal seeking) and for an
 *         unknown id.
 */
int16_t pqlf_class_steering_deg(uint8_t class_id);
#endif

#ifdef __cplusplus
}
#endif

#endif /* PQLF_INFER_H */
