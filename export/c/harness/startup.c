/* SPDX-License-Identifier: MIT */
/*
 * startup.c - minimal Cortex-M start-up for the bare-metal images: vector table, reset
 * handler (copy .data, zero .bss, call main, exit over semihosting), fault handler and the
 * semihosting calls. No C library.
 */
#include <stdint.h>

#include "semihost.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);

void reset_handler(void);
void fault_handler(void);

typedef void (*vector_t)(void);

__attribute__((section(".vectors"), used)) static const vector_t vectors[16] = {
    (vector_t)(uintptr_t)&_estack, /* initial stack pointer */
    reset_handler,                 /* reset */
    fault_handler,                 /* NMI */
    fault_handler,                 /* HardFault */
    fault_handler,                 /* MemManage */
    fault_handler,                 /* BusFault */
    fault_handler,                 /* UsageFault */
    0,                             /* reserved */
    0,                             /* reserved */
    0,                             /* reserved */
    0,                             /* reserved */
    fault_handler,                 /* SVCall */
    fault_handler,                 /* DebugMonitor */
    0,                             /* reserved */
    fault_handler,                 /* PendSV */
    fault_handler,                 /* SysTick */
};

uint32_t semihost_call(uint32_t op, const void *arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void semihost_write0(const char *text) { (void)semihost_call(SEMIHOST_SYS_WRITE0, text); }

void semihost_exit(uint32_t reason)
{
    /* AArch32 SYS_EXIT takes the reason code itself in r1. */
    (void)semihost_call(SEMIHOST_SYS_EXIT, (const void *)(uintptr_t)reason);
    for (;;) {
    }
}

char *fmt_str(char *out, const char *text)
{
    while (*text != '\0') {
        *out++ = *text++;
    }
    *out = '\0';
    return out;
}

char *fmt_i32(char *out, int32_t value)
{
    char digits[12];
    int n = 0;
    uint32_t magnitude = value < 0 ? (uint32_t)0 - (uint32_t)value : (uint32_t)value;
    if (value < 0) {
        *out++ = '-';
    }
    do {
        digits[n++] = (char)('0' + (int)(magnitude % 10u));
        magnitude /= 10u;
    } while (magnitude != 0u);
    while (n > 0) {
        *out++ = digits[--n];
    }
    *out = '\0';
    return out;
}

void reset_handler(void)
{
    uint32_t *src = &_sidata;
    uint32_t *dst = &_sdata;
    while (dst < &_edata) {
        *dst++ = *src++;
    }
    for (dst = &_sbss; dst < &_ebss; ++dst) {
        *dst = 0u;
    }
    semihost_exit(main() == 0 ? SEMIHOST_ADP_STOPPED_APPLICATION_EXIT : SEMIHOST_ADP_STOPPED_RUNTIME_ERROR);
}

void fault_handler(void)
{
    semihost_write0("FAULT\n");
    semihost_exit(SEMIHOST_ADP_STOPPED_RUNTIME_ERROR);
}
