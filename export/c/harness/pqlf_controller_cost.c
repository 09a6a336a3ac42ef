/* SPDX-License-Identifier: MIT */
/*
 * pqlf_controller_cost.c - instructions per pqlf_step on QEMU mps2-an386 (Cortex-M4) or microbit
 * (Cortex-M0; its SysTick is QEMU's armv7m one, clocked at 16 MHz) under -icount: replays the recorded
 * ticks of pqlf_cost_frames.h (written by export/controller_cost.py) and times each step with SysTick.
 * The M0 is built with a shorter nop block (-DPQLF_COST_NOPS=256): Thumb-1 literal loads reach 1 KiB.
 * Reports over semihosting:
 *   "cal <empty> <nops>"            SysTick counts of an empty span and of PQLF_COST_NOPS nops
 *   "tick <kernel> <secured> <k> <count> <mode> <class>"  per tick, with the fixed-point kernel (1)
 *                                   and the table (0), plain (0) and secured (1); the Python side
 *                                   scales counts to instructions.
 * The secured replay is the same ticks as secured frames (id + PQLF_SECOC_ID_OFFSET, DLC 16, the FV =
 * the recorded alive counter, CRC, CMAC_5) under a key made here at run time from SysTick readings:
 * no key is in a file, and AES's cost does not depend on the key.
 * Built with -DPQLF_COST_STAGES (and the step with -include pqlf_stage_marks.h) the plain replays also report
 *   "stage <kernel> <k> <c1> <c2> <c3> <c4> <c5>"  SysTick counts of the frame and sensor checks, the
 *                                   geometry, the policy, the executor and the output frames (a stage a
 *                                   tick skips, e.g. the geometry of a STOP tick, is -1).
 */
#include <stdbool.h>
#include <stdint.h>

#include "pqlf_controller.h"
#include "pqlf_cost_frames.h"
#include "semihost.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#ifndef PQLF_COST_NOPS
#define PQLF_COST_NOPS 1000
#endif
#define PQLF_STR(x) #x
#define PQLF_XSTR(x) PQLF_STR(x)

static pqlf_state controller;
static pqlf_can_frame secured[PQLF_COST_FRAMES];
static uint8_t key[PQLF_AES128_KEY_BYTES];
#ifdef PQLF_COST_STAGES
#define NOT_HIT 0xFFFFFFFFu
volatile uint32_t pqlf_stage_at[5];
#endif
static char line[96];

static uint32_t elapsed(uint32_t before, uint32_t after)
{
    return (before - after) & 0xFFFFFFu; /* SysTick counts down, 24 bits */
}

static void report(const char *what, const int32_t *values, int n)
{
    char *p = fmt_str(line, what);
    int i;
    for (i = 0; i < n; ++i) {
        p = fmt_i32(fmt_str(p, " "), values[i]);
    }
    (void)fmt_str(p, "\n");
    semihost_write0(line);
}

static void calibrate(void)
{
    uint32_t t0 = SYST_CVR, t1 = SYST_CVR, t2;
    __asm__ volatile(".rept " PQLF_XSTR(PQLF_COST_NOPS) "\n\tnop\n\t.endr" ::: "memory");
    t2 = SYST_CVR;
    const int32_t values[3] = {(int32_t)elapsed(t0, t1), (int32_t)elapsed(t1, t2), PQLF_COST_NOPS};
    report("cal", values, 3);
}

/* CRC-8/SAE-J1850 (poly 0x1D, init and xor-out 0xFF), bit by bit: the sensor's side, not the step's table. */
static uint8_t crc8_bits(const uint8_t *bytes, uint32_t n)
{
    uint32_t crc = 0xFFu, i, bit;
    for (i = 0; i < n; ++i) {
        crc ^= bytes[i];
        for (bit = 0; bit < 8u; ++bit) {
            crc = (crc & 0x80u) ? ((crc << 1) ^ 0x1Du) & 0xFFu : (crc << 1) & 0xFFu;
        }
    }
    return (uint8_t)(crc ^ 0xFFu);
}

/* The recorded frames as their sensors' secured frames (docs/SECURITY.md), under a run-time key. */
static void secure_frames(void)
{
    pqlf_cmac_ctx mac;
    uint8_t message[2 + 11], tag[PQLF_CMAC_TAG_BYTES];
    uint32_t i, j;
    for (i = 0; i < PQLF_AES128_KEY_BYTES; ++i) {
        key[i] = (uint8_t)(SYST_CVR * 2654435761u >> 24);
    }
    pqlf_cmac_init(&mac, key);
    for (i = 0; i < PQLF_COST_FRAMES; ++i) {
        pqlf_can_frame *f = &secured[i];
        *f = pqlf_cost_frames[i];
        f->id += PQLF_SECOC_ID_OFFSET;
        f->dlc = PQLF_SECOC_CAN_FD_BYTES;
        f->flags = PQLF_FRAME_FD;
        f->data[8] = f->data[9] = f->data[10] = 0u; /* FV = the alive counter */
        message[0] = (uint8_t)(f->id & 0xFFu);
        message[1] = (uint8_t)(f->id >> 8);
        for (j = 0; j < 7u; ++j) {
            message[2u + j] = f->data[j];
        }
        f->data[7] = crc8_bits(message, 9u);
        for (j = 7; j < 11u; ++j) {
            message[2u + j] = f->data[j];
        }
        pqlf_cmac(&mac, message, sizeof message, tag);
        for (j = 0; j < PQLF_SECOC_CAN_MAC_BYTES; ++j) {
            f->data[11u + j] = tag[j];
        }
    }
    pqlf_cmac_clear(&mac);
}

#ifdef PQLF_COST_STAGES
static void report_stages(bool use_kernel, uint32_t k, uint32_t before, uint32_t after)
{
    int32_t values[7] = {use_kernel ? 1 : 0, (int32_t)k, -1, -1, -1, -1, -1};
    uint32_t previous = before, i;
    for (i = 1u; i < 5u; ++i) {
        if (pqlf_stage_at[i] != NOT_HIT) {
            values[1u + i] = (int32_t)elapsed(previous, pqlf_stage_at[i]);
            previous = pqlf_stage_at[i];
        }
    }
    values[6] = (int32_t)elapsed(previous, after);
    report("stage", values, 7);
}
#endif

static void replay(bool use_kernel, bool secure)
{
    const pqlf_can_frame *frames = secure ? secured : pqlf_cost_frames;
    pqlf_config config;
    pqlf_can_frame out[2];
    pqlf_decision decision;
    uint32_t k;
    pqlf_config_defaults(&config);
    config.goal_mm[0] = PQLF_COST_GOAL_NORTH_MM;
    config.goal_mm[1] = PQLF_COST_GOAL_EAST_MM;
    config.use_kernel = use_kernel;
    pqlf_init(&controller, &config);
    if (secure) {
        pqlf_set_key(&controller, key);
    }
    for (k = 0; k < PQLF_COST_TICKS; ++k) {
        const uint32_t first = pqlf_cost_start[k], n = pqlf_cost_start[k + 1u] - first;
        uint32_t before, after;
#ifdef PQLF_COST_STAGES
        uint32_t i;
        for (i = 1u; i < 5u; ++i) {
            pqlf_stage_at[i] = NOT_HIT;
        }
#endif
        before = SYST_CVR;
        (void)pqlf_step(&controller, &frames[first], n, (int64_t)k, out, &decision);
        after = SYST_CVR;
#ifdef PQLF_COST_STAGES
        if (!secure) {
            report_stages(use_kernel, k, before, after);
        }
#endif
        {
            const int32_t values[6] = {use_kernel ? 1 : 0, secure ? 1 : 0,
                                       (int32_t)k,         (int32_t)elapsed(before, after),
                                       decision.mode,      decision.class_id};
            report("tick", values, 6);
        }
    }
}

int main(void)
{
    SYST_RVR = 0xFFFFFFu;
    SYST_CVR = 0u;
    SYST_CSR = 5u; /* enabled, processor clock, no interrupt */
    calibrate();
    secure_frames();
    replay(true, false);
    replay(false, false);
    replay(true, true);
    replay(false, true);
    return 0;
}
