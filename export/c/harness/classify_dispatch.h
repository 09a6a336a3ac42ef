/* SPDX-License-Identifier: MIT */
/*
 * classify_dispatch.h - what both test runners (host_runner.c, qemu_main.c) call per vector:
 * the typed entry point the firmware would use (pqlf_classify_cm for the perceptron,
 * pqlf_classify_goal for the Q-network) whenever the ranges fit its uint16 arguments,
 * otherwise the generic pqlf_predict.
 */
#ifndef PQLF_CLASSIFY_DISPATCH_H
#define PQLF_CLASSIFY_DISPATCH_H

#include <stdbool.h>
#include <stdint.h>

#include "pqlf_infer.h"

#if PQLF_N_INPUTS == 3 || PQLF_HAS_GOAL_INPUTS
/* The first three inputs fit the sonar's uint16 ranges. */
static bool ranges_fit(const int32_t *values)
{
    bool fits = true;
    int i;
    for (i = 0; i < 3; ++i) {
        fits = fits && values[i] >= 0 && values[i] <= UINT16_MAX;
    }
    return fits;
}
#endif

/* The typed entry point (pqlf_classify_cm or pqlf_classify_goal) whenever the ranges fit it. */
static uint16_t classify(const int32_t *values)
{
#if PQLF_N_INPUTS == 3
    if (ranges_fit(values)) {
        return pqlf_classify_cm((uint16_t)values[0], (uint16_t)values[1], (uint16_t)values[2]);
    }
#elif PQLF_HAS_GOAL_INPUTS
    if (ranges_fit(values)) {
        return pqlf_classify_goal((uint16_t)values[0], (uint16_t)values[1], (uint16_t)values[2], values[3], values[4]);
    }
#endif
    return pqlf_predict(values);
}

#endif /* PQLF_CLASSIFY_DISPATCH_H */
