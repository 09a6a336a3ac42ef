/* SPDX-License-Identifier: MIT */
/*
 * pil_uart_cmsdk.c - PIL byte link on QEMU mps2-an386: UART0, the CMSDK APB UART at 0x40004000.
 * Waiting for a byte sleeps in WFI instead of spinning: the UART's receive interrupt (IRQ 0 on the
 * AN386) is enabled but masked by PRIMASK, so it is never taken, yet a pending enabled interrupt ends a
 * WFI (as on the chip; QEMU's NVIC raises the CPU's line ignoring PRIMASK). An emulated CPU that sleeps
 * leaves the host core to QEMU's I/O thread, which delivers the next byte: on a shared host this is
 * most of PIL's speed. Before sleeping the driver clears the UART's RX interrupt and the NVIC's pending
 * bit and looks once more, so a byte that arrives in between still ends the WFI (no lost wake-up).
 */
#include "pil_uart.h"

#define UART_DATA (*(volatile uint32_t *)0x40004000u)
#define UART_STATE (*(volatile uint32_t *)0x40004004u)
#define UART_CTRL (*(volatile uint32_t *)0x40004008u)
#define UART_INTCLEAR (*(volatile uint32_t *)0x4000400Cu)
#define UART_BAUDDIV (*(volatile uint32_t *)0x40004010u)
#define NVIC_ISER0 (*(volatile uint32_t *)0xE000E100u)
#define NVIC_ICPR0 (*(volatile uint32_t *)0xE000E280u)
#define STATE_TX_FULL 0x1u
#define STATE_RX_FULL 0x2u
#define CTRL_TX_RX_RXINT 0xBu /* TX and RX enabled, RX interrupt enabled */
#define INT_RX 0x2u
#define UART0_RX_IRQ 0u

void pil_uart_init(void)
{
    __asm__ volatile("cpsid i" ::: "memory");
    UART_BAUDDIV = 16u;
    UART_CTRL = CTRL_TX_RX_RXINT;
    NVIC_ISER0 = 1u << UART0_RX_IRQ;
}

uint8_t pil_uart_get(void)
{
    while (!(UART_STATE & STATE_RX_FULL)) {
        UART_INTCLEAR = INT_RX;
        NVIC_ICPR0 = 1u << UART0_RX_IRQ;
        if (!(UART_STATE & STATE_RX_FULL)) {
            __asm__ volatile("wfi" ::: "memory");
        }
    }
    return (uint8_t)(UART_DATA & 0xFFu);
}

void pil_uart_put(uint8_t byte)
{
    while (UART_STATE & STATE_TX_FULL) {
    }
    UART_DATA = byte;
}

void pil_uart_flush(void) {}
