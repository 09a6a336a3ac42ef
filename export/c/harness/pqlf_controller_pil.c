/* SPDX-License-Identifier: MIT */
/*
 * pqlf_controller_pil.c - the controller step on QEMU's mps2-an386 (Cortex-M4) or microbit (Cortex-M0),
 * in lockstep with the bench over the emulated UART0 (QEMU's first -serial; the machine's driver is
 * pil_uart_cmsdk.c or pil_uart_nrf51.c). Per message:
 *   bench -> image  'C' + sizeof(pqlf_config) bytes      the configuration (little endian, as the host's)
 *                   'T' + n (uint16 LE) + n bytes         one tick: the serial bytes read since the last
 *                   'Q'                                   quit (main returns: SYS_EXIT 0)
 *   image -> bench  'R' + m (uint8) + m bytes + 20 bytes  the tick's COMMAND/STATUS frames, then the
 *                                                         decision (steering, speed, distance, bearing
 *                                                         int32 LE; mode, class, policy class, faults)
 * The tick index counts 'T' messages from 0. The image answers every message it can read; a bench that
 * gets no answer in time stops it (hil/firmware/pil.py).
 */
#include <stdint.h>
#include <string.h>

#include "pil_uart.h"
#include "pqlf_controller.h"

static pqlf_state state;
static uint8_t input[4096];

static void put32(int32_t value)
{
    uint32_t v = (uint32_t)value;
    int i;
    for (i = 0; i < 4; ++i) {
        pil_uart_put((uint8_t)(v >> (8 * i)));
    }
}

static void tick(int64_t k)
{
    uint8_t out[PQLF_SERIAL_OUT_BYTES];
    pqlf_decision d;
    uint32_t n = pil_uart_get(), i, m;
    n |= (uint32_t)pil_uart_get() << 8;
    for (i = 0; i < n; ++i) {
        uint8_t byte = pil_uart_get();
        if (i < sizeof input) {
            input[i] = byte;
        }
    }
    m = pqlf_step_serial(&state, input, n < sizeof input ? n : (uint32_t)sizeof input, k, out, sizeof out, &d);
    pil_uart_put('R');
    pil_uart_put((uint8_t)m);
    for (i = 0; i < m; ++i) {
        pil_uart_put(out[i]);
    }
    put32(d.steering_cdeg);
    put32(d.speed_mmps);
    put32(d.distance_mm);
    put32(d.bearing);
    pil_uart_put(d.mode);
    pil_uart_put(d.class_id);
    pil_uart_put((uint8_t)d.policy_class);
    pil_uart_put(d.faults);
}

int main(void)
{
    pqlf_config config;
    int64_t k = 0;
    pil_uart_init();
    pqlf_config_defaults(&config);
    pqlf_init(&state, &config);
    for (;;) {
        uint8_t kind = pil_uart_get();
        if (kind == 'C') {
            uint8_t *raw = (uint8_t *)&config;
            uint32_t i;
            for (i = 0; i < sizeof config; ++i) {
                raw[i] = pil_uart_get();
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
