/* SPDX-License-Identifier: MIT */
/*
 * size_main.c - the smallest firmware that uses the kernel, linked only to measure what the
 * kernel and model cost in flash and RAM on a Cortex-M (startup and vector table included).
 */
#include <stdint.h>

#include "pqlf_infer.h"

volatile int32_t pqlf_size_inputs[PQLF_N_INPUTS];
volatile uint16_t pqlf_size_result;

int main(void)
{
    int32_t inputs[PQLF_N_INPUTS];
    int i;
    for (i = 0; i < PQLF_N_INPUTS; ++i) {
        inputs[i] = pqlf_size_inputs[i];
    }
#if PQLF_N_INPUTS == 3
    pqlf_size_result = pqlf_classify_cm((uint16_t)inputs[0], (uint16_t)inputs[1], (uint16_t)inputs[2]);
#elif PQLF_HAS_GOAL_INPUTS
    pqlf_size_result =
        pqlf_classify_goal((uint16_t)inputs[0], (uint16_t)inputs[1], (uint16_t)inputs[2], inputs[3], inputs[4]);
#endif
    pqlf_size_result = (uint16_t)(pqlf_size_result + pqlf_predict(inputs));
    return 0;
}
