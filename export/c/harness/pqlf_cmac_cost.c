/* SPDX-License-Identifier: MIT */
/*
 * pqlf_cmac_cost.c - instructions per AES-CMAC operation on QEMU mps2-an386 (Cortex-M4) under -icount,
 * timed with SysTick as pqlf_controller_cost.c times the step (export/cmac_build.py scales the counts).
 * Reports over semihosting:
 *   "cal <empty> <nops> <n>"   SysTick counts of an empty span and of n nops
 *   "op <name> <count>"        SysTick counts of one call: the key schedule, a context's set-up, one
 *                              AES block, the CMAC of 0, 16 and 64 bytes, the check of a 4-byte
 *                              truncated tag of a 16-byte message
 * The key and message are fixed filler bytes: the code takes the same path for any of them.
 */
#include <stdint.h>

#include "pqlf_cmac.h"
#include "semihost.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define PQLF_COST_NOPS 1000
#define PQLF_COST_MESSAGE 64u

static pqlf_aes128 aes;
static pqlf_cmac_ctx ctx;
static uint8_t key[PQLF_AES128_KEY_BYTES];
static uint8_t message[PQLF_COST_MESSAGE];
static uint8_t tag[PQLF_CMAC_TAG_BYTES];
static volatile uint32_t sink;
static char line[64];

static uint32_t elapsed(uint32_t before, uint32_t after)
{
    return (before - after) & 0xFFFFFFu; /* SysTick counts down, 24 bits */
}

static void report(const char *name, uint32_t count)
{
    char *p = fmt_str(fmt_str(line, "op "), name);
    p = fmt_i32(fmt_str(p, " "), (int32_t)count);
    (void)fmt_str(p, "\n");
    semihost_write0(line);
}

static void calibrate(void)
{
    uint32_t t0 = SYST_CVR, t1 = SYST_CVR, t2;
    char *p;
    __asm__ volatile(".rept 1000\n\tnop\n\t.endr" ::: "memory");
    t2 = SYST_CVR;
    p = fmt_i32(fmt_str(line, "cal "), (int32_t)elapsed(t0, t1));
    p = fmt_i32(fmt_str(p, " "), (int32_t)elapsed(t1, t2));
    p = fmt_i32(fmt_str(p, " "), PQLF_COST_NOPS);
    (void)fmt_str(p, "\n");
    semihost_write0(line);
}

static void cmac_of(const char *name, uint32_t length)
{
    uint32_t before = SYST_CVR, after;
    pqlf_cmac(&ctx, message, length, tag);
    after = SYST_CVR;
    report(name, elapsed(before, after));
}

int main(void)
{
    uint32_t i, before, after;
    for (i = 0u; i < PQLF_AES128_KEY_BYTES; ++i) {
        key[i] = (uint8_t)(0x2Bu + 7u * i);
    }
    for (i = 0u; i < PQLF_COST_MESSAGE; ++i) {
        message[i] = (uint8_t)(0xA5u ^ (13u * i));
    }
    SYST_RVR = 0xFFFFFFu;
    SYST_CVR = 0u;
    SYST_CSR = 5u; /* enabled, processor clock, no interrupt */
    calibrate();
    before = SYST_CVR;
    pqlf_aes128_key_schedule(&aes, key);
    after = SYST_CVR;
    report("key_schedule", elapsed(before, after));
    before = SYST_CVR;
    pqlf_aes128_encrypt_block(&aes, message, tag);
    after = SYST_CVR;
    report("aes_block", elapsed(before, after));
    before = SYST_CVR;
    pqlf_cmac_init(&ctx, key);
    after = SYST_CVR;
    report("cmac_init", elapsed(before, after));
    cmac_of("cmac_0", 0u);
    cmac_of("cmac_16", 16u);
    cmac_of("cmac_64", PQLF_COST_MESSAGE);
    pqlf_cmac(&ctx, message, 16u, tag);
    before = SYST_CVR;
    sink = pqlf_cmac_verify(&ctx, message, 16u, tag, 4u) ? 1u : 0u;
    after = SYST_CVR;
    report("verify_16_tag_4", elapsed(before, after));
    return sink == 1u ? 0 : 1;
}
