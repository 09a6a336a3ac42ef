/*
 * pqlf_infer.h — integer-only inference for a pqlf dense ReLU network (C99, no heap, no float).
 *
 * Drop pqlf_infer.h, pqlf_infer.c and the generated pqlf_model.h into a firmware project and
 * compile pqlf_infer.c with it. Every number format, the rounding mode and the [out][in]
 * weight layout are documented at the top of pqlf_model.h.
 *
 * Arithmetic (identical to the Python reference controller/fixed_point.py):
 *   x[i]   = clamp(inputs[i], low[i], high[i])                 integers in the model's units
 *   acc[o] = bias[o] + sum_i weight[o][i] * x[i]                int32, no overflow (proven)
 *   hidden: y[o] = clamp(floor((acc[o]*mult[o] + 2^(shift[o]-1)) / 2^shift[o]), 0, 32767)   int16, per unit
 *   output: the raw int32 accumulators of the last layer.
 * Reentrant: all working memory is on the stack (see PQLF_STACK_BUFFER_BYTES).
 */
#ifndef PQLF_INFER_H
#define PQLF_INFER_H

#include <stdint.h>

#include "pqlf_model.h"

#ifdef __cplusplus
extern "C" {
#endif

/* inputs[PQLF_N_INPUTS] in the model's input units (any int32: clamped to the trained range);
 * writes outputs[PQLF_N_OUTPUTS], the raw output-layer integers (their real scale is in pqlf_model.h). */
void pqlf_infer(const int32_t *inputs, int32_t *outputs);

/* Index of the largest of values[0..n-1]; the lowest index wins a tie. n must be >= 1. */
uint16_t pqlf_argmax(const int32_t *values, uint16_t n);

/* pqlf_argmax of pqlf_infer: the class id (or greedy action) for one input vector. */
uint16_t pqlf_predict(const int32_t *inputs);

#if PQLF_N_INPUTS == 3
/* The perceptron's entry point: three sonar ranges in whole cm (0..65535) -> class id. */
uint8_t pqlf_classify_cm(uint16_t left_cm, uint16_t front_cm, uint16_t right_cm);
#endif

#if PQLF_HAS_GOAL_INPUTS
/* The PQLF Q-network's entry point -> class id (the greedy action). Ranges in whole cm as the sonar
 * sends them; the goal's bearing relative to the heading in milliradians, clockwise positive, and
 * its distance in whole cm, converted by the caller as lround(rad * 1000) and lround(m * 100)
 * (C99 lround: ties away from zero) and saturated to int32. Every input is clamped to its range. */
uint8_t pqlf_classify_goal(uint16_t left_cm, uint16_t front_cm, uint16_t right_cm, int32_t goal_bearing_mrad,
                           int32_t goal_distance_cm);
#endif

#if PQLF_HAS_CLASS_TABLE
/* Name of a class ("CLEAR", "FRONT", ...), or "?" for an unknown id. */
const char *pqlf_class_name(uint8_t class_id);
/* Steering angle in degrees, clockwise positive; PQLF_STEER_TO_GOAL for class 0 (goal seeking)
 * and for an unknown id. */
int16_t pqlf_class_steering_deg(uint8_t class_id);
#endif

#ifdef __cplusplus
}
#endif

#endif /* PQLF_INFER_H */
