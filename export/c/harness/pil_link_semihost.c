/* SPDX-License-Identifier: MIT */
/*
 * pil_link_semihost.c - the PIL image's byte link (pil_uart.h) over semihosting files instead of the UART,
 * for batches: the bench writes a whole batch of recorded trials into pil_in.bin (QEMU's working folder),
 * the image reads it 1 KiB per SYS_READ and writes its answers to pil_out.bin 1 KiB per SYS_WRITE.
 * The UART takes one byte per pass of QEMU's I/O loop (the CMSDK UART holds one byte, the nRF51 six);
 * a semihosting call moves a KiB in one trap, so the step, not the transport, sets the pace. The main
 * (pqlf_controller_pil.c) and the step are the same as over the UART; only the bytes' way differs.
 * The end of pil_in.bin before a 'Q' is an error (SYS_EXIT 1, output flushed).
 */
#include "pil_uart.h"
#include "semihost.h"

#define CHUNK 1024u
#define MODE_RB 1u /* fopen "rb" */
#define MODE_WB 5u /* fopen "wb" */

static uint8_t in_buf[CHUNK], out_buf[CHUNK];
static uint32_t in_at, in_end, out_at;
static uint32_t in_handle, out_handle;

static uint32_t open_file(const char *name, uint32_t length, uint32_t mode)
{
    const uint32_t args[3] = {(uint32_t)(uintptr_t)name, mode, length};
    uint32_t handle = semihost_call(SEMIHOST_SYS_OPEN, args);
    if (handle == 0xFFFFFFFFu) {
        semihost_write0("PIL: cannot open the batch files\n");
        semihost_exit(SEMIHOST_ADP_STOPPED_RUNTIME_ERROR);
    }
    return handle;
}

void pil_uart_init(void)
{
    in_handle = open_file("pil_in.bin", 10u, MODE_RB);
    out_handle = open_file("pil_out.bin", 11u, MODE_WB);
}

void pil_uart_flush(void)
{
    const uint32_t args[3] = {out_handle, (uint32_t)(uintptr_t)out_buf, out_at};
    if (out_at > 0u && semihost_call(SEMIHOST_SYS_WRITE, args) != 0u) {
        semihost_write0("PIL: cannot write the answers\n");
        semihost_exit(SEMIHOST_ADP_STOPPED_RUNTIME_ERROR);
    }
    out_at = 0u;
}

uint8_t pil_uart_get(void)
{
    if (in_at == in_end) {
        const uint32_t args[3] = {in_handle, (uint32_t)(uintptr_t)in_buf, CHUNK};
        uint32_t not_read = semihost_call(SEMIHOST_SYS_READ, args); /* the bytes it did not read */
        in_at = 0u;
        in_end = CHUNK - (not_read > CHUNK ? CHUNK : not_read);
        if (in_end == 0u) {
            pil_uart_flush();
            semihost_write0("PIL: the batch ended before its 'Q'\n");
            semihost_exit(SEMIHOST_ADP_STOPPED_RUNTIME_ERROR);
        }
    }
    return in_buf[in_at++];
}

void pil_uart_put(uint8_t byte)
{
    out_buf[out_at++] = byte;
    if (out_at == CHUNK) {
        pil_uart_flush();
    }
}
