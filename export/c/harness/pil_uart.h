/* SPDX-License-Identifier: MIT */
/* pil_uart.h - the byte link of the PIL image (pqlf_controller_pil.c) to QEMU's first -serial, one
 * driver per machine: pil_uart_cmsdk.c (mps2-an386, Cortex-M4), pil_uart_nrf51.c (microbit, Cortex-M0).
 * Both sleep in WFI until a byte comes (no interrupt is taken). pil_link_semihost.c is the same link over
 * semihosting files, for batches. pil_uart_flush sends what a buffered link holds (the UARTs hold nothing). */
#ifndef PQLF_PIL_UART_H
#define PQLF_PIL_UART_H

#include <stdint.h>

void pil_uart_init(void);
uint8_t pil_uart_get(void);
void pil_uart_put(uint8_t byte);
void pil_uart_flush(void);

#endif
