/* SPDX-License-Identifier: MIT */
/* pil_uart_cmsdk.c - PIL byte link on QEMU mps2-an386: UART0, the CMSDK APB UART at 0x40004000. */
#include "pil_uart.h"

#define UART_DATA (*(volatile uint32_t *)0x40004000u)
#define UART_STATE (*(volatile uint32_t *)0x40004004u)
#define UART_CTRL (*(volatile uint32_t *)0x40004008u)
#define UART_BAUDDIV (*(volatile uint32_t *)0x40004010u)
#define STATE_TX_FULL 0x1u
#define STATE_RX_FULL 0x2u

void pil_uart_init(void)
{
    UART_BAUDDIV = 16u;
    UART_CTRL = 0x3u; /* TX and RX enabled */
}

uint8_t pil_uart_get(void)
{
    while (!(UART_STATE & STATE_RX_FULL)) {
    }
    return (uint8_t)(UART_DATA & 0xFFu);
}

void pil_uart_put(uint8_t byte)
{
    while (UART_STATE & STATE_TX_FULL) {
    }
    UART_DATA = byte;
}
