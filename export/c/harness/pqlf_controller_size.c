/* SPDX-License-Identifier: MIT */
/*
 * pqlf_controller_size.c - the smallest firmware that runs the whole controller (the CAN step with
 * the fixed-point kernel and its model, the AES-CMAC of the secured frames, one pqlf_state), linked only
 * to measure flash, RAM and the worst stack on a Cortex-M (export/controller_cost.py). Inputs are
 * volatile so nothing folds away (the key too: a real image reads it from its key store).
 */
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "pqlf_controller.h"

static pqlf_state controller;
volatile pqlf_can_frame pqlf_size_in[4];
volatile uint32_t pqlf_size_n;
volatile uint8_t pqlf_size_out;
volatile uint8_t pqlf_size_key[PQLF_AES128_KEY_BYTES];
volatile uint32_t pqlf_size_fv;

int main(void)
{
    pqlf_config config;
    pqlf_can_frame frames[4], out[2];
    int64_t tick;
    uint32_t i;
    pqlf_config_defaults(&config);
    config.use_kernel = true;
    pqlf_freshness fv;
    uint8_t key[PQLF_AES128_KEY_BYTES];
    for (i = 0; i < PQLF_AES128_KEY_BYTES; ++i) {
        key[i] = pqlf_size_key[i];
    }
    pqlf_init(&controller, &config);
    pqlf_set_key(&controller, key);
    pqlf_get_freshness(&controller, &fv);
    fv.tx_next = pqlf_size_fv;
    pqlf_set_freshness(&controller, &fv);
    for (tick = 0; tick < 3; ++tick) {
        for (i = 0; i < 4u; ++i) {
            frames[i] = pqlf_size_in[i];
        }
        pqlf_size_out = pqlf_step(&controller, frames, pqlf_size_n & 3u, tick, out, NULL);
    }
    pqlf_clear_key(&controller);
    return 0;
}
