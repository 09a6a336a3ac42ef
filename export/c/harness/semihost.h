/* SPDX-License-Identifier: MIT */
/* semihost.h - the few ARM semihosting calls the bare-metal images use (no C library). */
#ifndef PQLF_SEMIHOST_H
#define PQLF_SEMIHOST_H

#include <stdint.h>

#define SEMIHOST_SYS_OPEN 0x01u
#define SEMIHOST_SYS_WRITE0 0x04u
#define SEMIHOST_SYS_WRITE 0x05u
#define SEMIHOST_SYS_READ 0x06u
#define SEMIHOST_SYS_EXIT 0x18u
#define SEMIHOST_ADP_STOPPED_APPLICATION_EXIT 0x20026u /* QEMU exits with status 0 */
#define SEMIHOST_ADP_STOPPED_RUNTIME_ERROR 0x20023u    /* QEMU exits with status 1 */

/* One call: op in r0, arg (a pointer to the call's argument words, or a value) in r1; returns r0. */
uint32_t semihost_call(uint32_t op, const void *arg);
void semihost_write0(const char *text);
void semihost_exit(uint32_t reason);

/* Small formatting helpers into a caller's buffer; each returns the new end. */
char *fmt_str(char *out, const char *text);
char *fmt_i32(char *out, int32_t value);

#endif
