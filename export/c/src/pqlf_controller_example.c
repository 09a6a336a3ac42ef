/* SPDX-License-Identifier: MIT */
/*
 * pqlf_controller_example.c - how firmware calls the controller step: the CAN receive interrupt
 * queues frames, a 100 ms timer runs pqlf_step on them and sends what it returns. The board_*
 * functions are the board's (declared, not defined here); everything else is as shipped. Compiles
 * for Cortex-M0 and M4 (tests/firmware/test_arm.py). For a UART, feed the bytes read since the last
 * tick to pqlf_step_serial and write out[0..n-1] instead.
 */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "pqlf_controller.h"

#define RX_QUEUE 32u

void board_irq_disable(void);
void board_irq_enable(void);
void board_can_send(const pqlf_can_frame *frame);

static pqlf_state controller;
static pqlf_can_frame rx[RX_QUEUE];
static volatile uint32_t rx_count;
static int64_t tick;

void pqlf_example_init(int32_t goal_north_mm, int32_t goal_east_mm)
{
    pqlf_config config;
    pqlf_config_defaults(&config);
    config.goal_mm[0] = goal_north_mm;
    config.goal_mm[1] = goal_east_mm;
    pqlf_init(&controller, &config);
}

/* CAN receive interrupt: queue the frame. A full queue drops it; the step then sees a gap in the
 * alive counter, and a sensor that stays silent goes stale: STOP. */
void pqlf_example_can_rx(uint32_t id, uint8_t flags, uint8_t dlc, const uint8_t *data)
{
    pqlf_can_frame *frame;
    if (rx_count >= RX_QUEUE) {
        return;
    }
    frame = &rx[rx_count];
    frame->id = id;
    frame->flags = flags;
    frame->dlc = dlc;
    memcpy(frame->data, data, dlc < PQLF_CAN_MAX_DLC ? dlc : PQLF_CAN_MAX_DLC);
    rx_count = rx_count + 1u;
}

/* The 100 ms timer: one tick on everything received since the last one. */
void pqlf_example_tick(void)
{
    pqlf_can_frame frames[RX_QUEUE], out[2];
    uint32_t n, i;
    uint8_t count;
    board_irq_disable();
    n = rx_count;
    memcpy(frames, rx, n * sizeof frames[0]);
    rx_count = 0;
    board_irq_enable();
    count = pqlf_step(&controller, frames, n, tick, out, NULL);
    ++tick;
    for (i = 0; i < count; ++i) {
        board_can_send(&out[i]);
    }
}
