/* SPDX-License-Identifier: MIT */
/*
 * pqlf_controller_size.c - the smallest firmware that runs the whole controller (the CAN step with
 * the fixed-point kernel and its model, one pqlf_state), linked only to measure flash, RAM and the
 * worst stack on a Cortex-M (export/controller_cost.py). Inputs are volatile so nothing folds away.
 */
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "pqlf_controller.h"

static pqlf_state controller;
volatile pqlf_can_frame pqlf_size_in[4];
volatile uint32_t pqlf_size_n;
volatile uint8_t pqlf_size_out;

int main(void)
{
    pqlf_config config;
    pqlf_can_frame frames[4], out[2];
    int64_t tick;
    uint32_t i;
    pqlf_config_defaults(&config);
    config.use_kernel = true;
    pqlf_init(&controller, &config);
    for (tick = 0; tick < 3; ++tick) {
        for (i = 0; i < 4u; ++i) {
            frames[i] = pqlf_size_in[i];
        }
        pqlf_size_out = pqlf_step(&controller, frames, pqlf_size_n & 3u, tick, out, NULL);
    }
    return 0;
}
