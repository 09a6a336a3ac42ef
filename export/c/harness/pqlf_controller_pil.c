/* SPDX-License-Identifier: MIT */
/*
 * pqlf_controller_pil.c - the controller step on QEMU's mps2-an386 (Cortex-M4), in lockstep with the
 * bench over the emulated UART0 (CMSDK APB UART at 0x40004000; QEMU's first -serial). Per message:
 *   bench -> image  'C' + sizeof(pqlf_config) bytes      the configuration (little endian, as the host's)
 *                   'T' + n (uint16 LE) + n bytes         one tick: the serial bytes read since the last
 *                   'Q'                                   quit (SYS_EXIT 0)
 *   image -> bench  'R' + m (uint8) + m bytes + 20 bytes  the tick's COMMAND/STATUS frames, then the
 *                                                         decision (steering, speed, distance, bearing
 *                                                         int32 LE; mode, class, policy class, faults)
 * The tick index counts 'T' messages from 0. The image answers every message it can read; a bench that
 * gets no answer in time stops it (hil/firmware_pil.py).
 */
#include <stdint.h>
#include <string.h>

#include "pqlf_controller.h"
#include "semihost.h"

#define UART_DATA (*(volatile uint32_t *)0x40004000u)
#define UART_STATE (*(volatile uint32_t *)0x40004004u)
#define UART_CTRL (*(volatile uint32_t *)0x40004008u)
#define UART_BAUDDIV (*(volatile uint32_t *)0x40004010u)
#define STATE_TX_FULL 0x1u
#define STATE_RX_FULL 0x2u

static pqlf_state state;
static uint8_t input[4096];

static uint8_t uart_get(void)
{
    while (!(UART_STATE & STATE_RX_FULL)) {
    }
    return (uint8_t)(UART_DATA & 0xFFu);
}

static void uart_put(uint8_t byte)
{
    while (UART_STATE & STATE_TX_FULL) {
    }
    UART_DATA = byte;
}

static void put32(int32_t value)
{
    uint32_t v = (uint32_t)value;
    int i;
    for (i = 0; i < 4; ++i) {
        uart_put((uint8_t)(v >> (8 * i)));
    }
}

static void tick(int64_t k)
{
    uint8_t out[PQLF_SERIAL_OUT_BYTES];
    pqlf_decision d;
    uint32_t n = uart_get(), i, m;
    n |= (uint32_t)uart_get() << 8;
    for (i = 0; i < n; ++i) {
        uint8_t byte = uart_get();
        if (i < sizeof input) {
            input[i] = byte;
        }
    }
    m = pqlf_step_serial(&state, input, n < sizeof input ? n : (uint32_t)sizeof input, k, out, sizeof out, &d);
    uart_put('R');
    uart_put((uint8_t)m);
    for (i = 0; i < m; ++i) {
        uart_put(out[i]);
    }
    put32(d.steering_cdeg);
    put32(d.speed_mmps);
    put32(d.distance_mm);
    put32(d.bearing);
    uart_put(d.mode);
    uart_put(d.class_id);
    uart_put((uint8_t)d.policy_class);
    uart_put(d.faults);
}

int main(void)
{
    pqlf_config config;
    int64_t k = 0;
    UART_BAUDDIV = 16u;
    UART_CTRL = 0x3u; /* TX and RX enabled */
    pqlf_config_defaults(&config);
    pqlf_init(&state, &config);
    for (;;) {
        uint8_t kind = uart_get();
        if (kind == 'C') {
            uint8_t *raw = (uint8_t *)&config;
            uint32_t i;
            for (i = 0; i < sizeof config; ++i) {
                raw[i] = uart_get();
            }
            pqlf_init(&state, &config);
            k = 0;
        } else if (kind == 'T') {
            tick(k++);
        } else if (kind == 'Q') {
            return 0;
        }
    }
}
