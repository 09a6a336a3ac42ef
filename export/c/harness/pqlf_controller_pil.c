/* SPDX-License-Identifier: MIT */
/*
 * pqlf_controller_pil.c - the controller step on QEMU's mps2-an386 (Cortex-M4) or microbit (Cortex-M0),
 * driven by the bench over the emulated UART0 (QEMU's first -serial; the machine's driver is
 * pil_uart_cmsdk.c or pil_uart_nrf51.c). Per message (integers little endian):
 *   bench -> image  'C' + sizeof(pqlf_config) bytes   a new controller (pqlf_init): a new trial, tick 0
 *                   'T' + n (u16) + n bytes            one serial tick: the bytes read since the last tick
 *                   'F' + k (u16) + k frames           one CAN tick: the frames received since the last
 *                                                      tick, each id (u32), flags (u8), length (u8) and
 *                                                      that many data bytes (the length is carried, not
 *                                                      assumed: CAN FD frames fit)
 *                   'Q'                                quit (main returns: SYS_EXIT 0)
 *   image -> bench  'R' + m (u8) + m bytes + decision  a serial tick's COMMAND/STATUS frames
 *                   'S' + k (u8) + k frames + decision a CAN tick's frames, each id (u32), length (u8),
 *                                                      data
 *                   'E' + kind                         a tick too large for the image's buffer (nothing
 *                                                      stepped: the bench stops rather than truncate)
 *   decision: steering, speed, distance, bearing (int32); mode, class, policy class, faults (u8).
 * The tick index counts tick messages since the last 'C'. Messages may be sent back to back without
 * waiting for the answers (the bench pipelines a whole recorded trial); the image answers each in
 * order. The same main runs over semihosting files for batches (pil_link_semihost.c). A CAN frame longer than pqlf_can_frame.data keeps its length (the step reads the DLC) and the
 * bytes that fit, as the host step's ctypes binding does.
 */
#include <stdint.h>
#include <string.h>

#include "pil_uart.h"
#include "pqlf_controller.h"

#define PIL_INPUT_BYTES 4096u
#define PIL_MAX_FRAMES (PIL_INPUT_BYTES / sizeof(pqlf_can_frame))

static pqlf_state state;
static union {
    uint8_t bytes[PIL_INPUT_BYTES];
    pqlf_can_frame frames[PIL_MAX_FRAMES];
} input;

static uint32_t get16(void)
{
    uint32_t low = pil_uart_get();
    return low | (uint32_t)pil_uart_get() << 8;
}

static uint32_t get32(void)
{
    uint32_t low = get16();
    return low | get16() << 16;
}

static void put32(int32_t value)
{
    uint32_t v = (uint32_t)value;
    int i;
    for (i = 0; i < 4; ++i) {
        pil_uart_put((uint8_t)(v >> (8 * i)));
    }
}

static void put_decision(const pqlf_decision *d)
{
    put32(d->steering_cdeg);
    put32(d->speed_mmps);
    put32(d->distance_mm);
    put32(d->bearing);
    pil_uart_put(d->mode);
    pil_uart_put(d->class_id);
    pil_uart_put((uint8_t)d->policy_class);
    pil_uart_put(d->faults);
}

static void too_large(uint8_t kind)
{
    pil_uart_put('E');
    pil_uart_put(kind);
}

static void serial_tick(int64_t k)
{
    uint8_t out[PQLF_SERIAL_OUT_BYTES];
    pqlf_decision d;
    uint32_t n = get16(), i, m;
    for (i = 0; i < n; ++i) {
        uint8_t byte = pil_uart_get();
        if (i < PIL_INPUT_BYTES) {
            input.bytes[i] = byte;
        }
    }
    if (n > PIL_INPUT_BYTES) {
        too_large('T');
        return;
    }
    m = pqlf_step_serial(&state, input.bytes, n, k, out, sizeof out, &d);
    pil_uart_put('R');
    pil_uart_put((uint8_t)m);
    for (i = 0; i < m; ++i) {
        pil_uart_put(out[i]);
    }
    put_decision(&d);
}

static void get_frame(pqlf_can_frame *f)
{
    uint32_t length, i;
    f->id = get32();
    f->flags = pil_uart_get();
    length = pil_uart_get();
    f->dlc = (uint8_t)length;
    memset(f->data, 0, sizeof f->data);
    for (i = 0; i < length; ++i) {
        uint8_t byte = pil_uart_get();
        if (i < sizeof f->data) {
            f->data[i] = byte;
        }
    }
}

static void can_tick(int64_t k)
{
    pqlf_can_frame out[2], spare;
    pqlf_decision d;
    uint32_t n = get16(), i, j, m;
    for (i = 0; i < n; ++i) {
        get_frame(i < PIL_MAX_FRAMES ? &input.frames[i] : &spare);
    }
    if (n > PIL_MAX_FRAMES) {
        too_large('F');
        return;
    }
    m = pqlf_step(&state, input.frames, n, k, out, &d);
    pil_uart_put('S');
    pil_uart_put((uint8_t)m);
    for (i = 0; i < m; ++i) {
        uint32_t length = out[i].dlc < sizeof out[i].data ? out[i].dlc : (uint32_t)sizeof out[i].data;
        put32((int32_t)out[i].id);
        pil_uart_put((uint8_t)length);
        for (j = 0; j < length; ++j) {
            pil_uart_put(out[i].data[j]);
        }
    }
    put_decision(&d);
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
            serial_tick(k++);
        } else if (kind == 'F') {
            can_tick(k++);
        } else if (kind == 'Q') {
            pil_uart_flush();
            return 0;
        }
    }
}
