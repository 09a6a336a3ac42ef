/* SPDX-License-Identifier: MIT */
/*
 * pil_uart_nrf51.c - PIL byte link on QEMU microbit (nRF51822, Cortex-M0): UART0 at 0x40002000.
 * QEMU 7.2 (hw/char/nrf51_uart.c) ignores every access until ENABLE = 4, accepts input only after
 * STARTRX and sends TXD only after STARTTX; RXDRDY / TXDRDY are the events polled (written 0 to
 * clear). The pin selects and BAUDRATE are stored but have no effect in the emulation; they are set
 * as on the chip (micro:bit's USB UART pins: TXD P0.24, RXD P0.25). Waiting for a byte sleeps in WFI,
 * woken by UART0's RXDRDY interrupt (IRQ 2), enabled but masked by PRIMASK: see pil_uart_cmsdk.c.
 */
#include "pil_uart.h"

#define UART_REG(offset) (*(volatile uint32_t *)(0x40002000u + (offset)))
#define UART_STARTRX UART_REG(0x000u)
#define UART_STARTTX UART_REG(0x008u)
#define UART_RXDRDY UART_REG(0x108u)
#define UART_TXDRDY UART_REG(0x11Cu)
#define UART_INTENSET UART_REG(0x304u)
#define UART_ENABLE UART_REG(0x500u)
#define UART_PSELTXD UART_REG(0x50Cu)
#define UART_PSELRXD UART_REG(0x514u)
#define UART_RXD UART_REG(0x518u)
#define UART_TXD UART_REG(0x51Cu)
#define UART_BAUDRATE UART_REG(0x524u)
#define ENABLE_UART 4u
#define BAUD_115200 0x01D7E000u
#define INTEN_RXDRDY 0x4u
#define NVIC_ISER0 (*(volatile uint32_t *)0xE000E100u)
#define NVIC_ICPR0 (*(volatile uint32_t *)0xE000E280u)
#define UART0_IRQ 2u

void pil_uart_init(void)
{
    __asm__ volatile("cpsid i" ::: "memory");
    UART_PSELTXD = 24u;
    UART_PSELRXD = 25u;
    UART_BAUDRATE = BAUD_115200;
    UART_ENABLE = ENABLE_UART;
    UART_STARTTX = 1u;
    UART_STARTRX = 1u;
    UART_INTENSET = INTEN_RXDRDY;
    NVIC_ISER0 = 1u << UART0_IRQ;
}

uint8_t pil_uart_get(void)
{
    while (UART_RXDRDY == 0u) {
        NVIC_ICPR0 = 1u << UART0_IRQ; /* the line is low here (no RXDRDY): nothing re-pends it */
        if (UART_RXDRDY == 0u) {
            __asm__ volatile("wfi" ::: "memory");
        }
    }
    UART_RXDRDY = 0u; /* before RXD: reading it raises the event again while bytes remain */
    return (uint8_t)(UART_RXD & 0xFFu);
}

void pil_uart_put(uint8_t byte)
{
    UART_TXDRDY = 0u;
    UART_TXD = byte;
    while (UART_TXDRDY == 0u) {
    }
}

void pil_uart_flush(void) {}
